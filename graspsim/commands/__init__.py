"""One module per ``graspsim`` subcommand, each with ``add_parser(subparsers)`` and ``main(args)``.

The options they share, one job a module: :mod:`~graspsim.commands.argtypes` (argparse types
over :mod:`graspsim.experiments.grammar`), :mod:`~graspsim.commands.scenario_options`,
:mod:`~graspsim.commands.tissue_options`, :mod:`~graspsim.commands.config_file`,
:mod:`~graspsim.commands.controller_options`, :mod:`~graspsim.commands.outputs` (``--out``),
:mod:`~graspsim.commands.sweeping` (the sweep commands) and :mod:`~graspsim.commands.helptext`.
"""
