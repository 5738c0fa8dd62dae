"""One module per ``graspsim`` subcommand; shared option parsing in :mod:`graspsim.commands.common`."""
