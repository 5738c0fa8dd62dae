"""What every controller shares: the interface and registry (:mod:`.base`), options by name
(:mod:`.options`), the scalar laws of both loops (:mod:`.laws`) and their typed records
(:mod:`.lawparams`)."""
