"""The names the subcommands share, gathered from the modules that define them.

:mod:`~graspsim.commands.argtypes` (argparse types), :mod:`~graspsim.commands.scenario_options`
(the scenario), :mod:`~graspsim.commands.tissue_options` (tissue laws),
:mod:`~graspsim.commands.config_file` (``--config``), :mod:`~graspsim.commands.controller_options`
(``--set``), :mod:`~graspsim.commands.outputs` (``--out``), :mod:`~graspsim.commands.sweeping`
(the sweep commands' options).
"""

from graspsim.commands.argtypes import natural, number, one_value, percent, positive_int, values
from graspsim.commands.config_file import (
    CONTROLLER_TABLE,
    MODEL_TABLE,
    PLANT_TABLE,
    controller_tables,
    load_config,
)
from graspsim.commands.controller_options import add_set_option, print_options, set_options
from graspsim.commands.outputs import atomic_dir, check_output_dir, print_json_result, write_json
from graspsim.commands.scenario_options import (
    add_noise_options,
    add_scenario_options,
    scenario_from_args,
)
from graspsim.commands.tissue_options import (
    MODEL_FIELDS,
    check_model_tissue,
    model_from,
    model_tissue_from,
    plant_tissue_from,
)

__all__ = [
    "CONTROLLER_TABLE", "MODEL_FIELDS", "MODEL_TABLE", "PLANT_TABLE", "add_noise_options", "add_scenario_options",
    "add_set_option", "atomic_dir", "check_model_tissue", "check_output_dir", "controller_tables", "load_config",
    "model_from", "model_tissue_from", "natural", "number", "one_value", "percent", "plant_tissue_from",
    "positive_int", "print_json_result", "print_options", "scenario_from_args", "set_options", "values",
    "write_json",
]
