"""An example controller package for graspsim (see ``controller.py``)."""
