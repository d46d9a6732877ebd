"""Layer 3, settings: the strict YAML reader (``reader``), typed settings of a side
(``side``), a scenario (``scenario``) and the network (``network``), the daemons' command
line laid over the YAML in one place (``cli``), and the assembly of a side from them
(``build``).  Imports the layers below (model, hal, core), never the runtime."""

from .scenario import Scenario, load_scenario
from .side import SideConfig, load_side_config

__all__ = ["Scenario", "SideConfig", "load_scenario", "load_side_config"]
