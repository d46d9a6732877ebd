"""Layer 3, settings: the strict YAML reader (``reader``), the schemas' conversion on msgspec
(``schema``; the package's one user of msgspec, with the device backends' own schemas), typed settings of a side
(``side``), a scenario (``scenario``) and the network (``network``), the daemons' command
line laid over the YAML in one place (``cli``), and the assembly of a side from them
(``build``).  Imports the layers below (model, hal, core), never the runtime."""

from .reader import ConfigError
from .scenario import Scenario, load_scenario, scenario_from_dict
from .side import SideConfig, load_side_config, side_config_from_dict

__all__ = ["ConfigError", "Scenario", "SideConfig", "load_scenario", "load_side_config", "scenario_from_dict",
           "side_config_from_dict"]
