"""The type the cores hold a scheme by, and the adapter that puts a plug-in scheme behind it.

Compiled code calls the methods of a class that admits interpreted subclasses (``Scheme``,
which a plug-in outside the compiled group subclasses) through Python's generic protocol,
each tuple argument boxed; through a class that admits none it calls them natively.  So the
built-in schemes derive from ``CompiledScheme`` and a plug-in's scheme is held through an
``InterpretedScheme`` that forwards each hook to it (docs/performance.md: 10 % of a
virtual run's loop).  A plug-in author sees none of this: they subclass ``Scheme``.
"""

from __future__ import annotations

from ..model.dynamics import PhantomOmni
from .control import MasterLaw, SlaveLaw, SlaveOutput
from .messages import MasterState, SlaveErrors
from .schemes import MasterCommand, Scheme, SchemeSettings, scheme_class

Vec3 = tuple[float, float, float]


class CompiledScheme(Scheme):
    """The base of the schemes compiled with the loop (paper, tdpa, wave: common.core.coupling),
    and the type the cores hold.  Compiled code calls the hooks of a class that admits
    interpreted subclasses (``Scheme``) through Python's generic protocol, every tuple boxed;
    through this class (which admits none) it calls them natively: measured 10 % of a
    virtual run's loop (docs/performance.md).  A plug-in scheme subclasses ``Scheme`` as
    the docs say; ``make_scheme`` puts an ``InterpretedScheme`` in front of it."""


class InterpretedScheme(CompiledScheme):
    """A plug-in scheme (an interpreted subclass of ``Scheme``) as the cores hold it: each
    hook forwarded to it.  Its state, observer and factors stay its own (shared, not copied)."""

    def __init__(self, plugin: Scheme) -> None:
        super().__init__(plugin.settings, plugin.model, plugin.torque_limit)
        self.plugin = plugin
        self.observer = plugin.observer
        self.beta = plugin.beta

    def on_peer(self, energy: Vec3, extension: Vec3) -> None:
        self.plugin.on_peer(energy, extension)

    def on_link_lost(self) -> None:
        self.plugin.on_link_lost()

    def slave_idle(self) -> None:
        self.plugin.slave_idle()

    def master_gravity_always(self, gravity_compensation: str) -> bool:
        return self.plugin.master_gravity_always(gravity_compensation)

    def master_torque(self, law: MasterLaw, dt: float, qm: Vec3, qmd: Vec3, g: Vec3,
                      then: tuple[Vec3, Vec3, Vec3], err: SlaveErrors) -> MasterCommand:
        return self.plugin.master_torque(law, dt, qm, qmd, g, then, err)

    def master_passivity(self, tau: Vec3, gravity: Vec3, qmd: Vec3, dt: float) -> Vec3:
        return self.plugin.master_passivity(tau, gravity, qmd, dt)

    def master_extension(self, tau: Vec3, gravity: Vec3, qmd: Vec3) -> Vec3:
        return self.plugin.master_extension(tau, gravity, qmd)

    def slave_torque(self, law: SlaveLaw, dt: float, m: MasterState, qs: Vec3, qsd: Vec3, qsdd: Vec3,
                     start: list[float] | None) -> tuple[Vec3, SlaveOutput]:
        return self.plugin.slave_torque(law, dt, m, qs, qsd, qsdd, start)

    def slave_extension(self) -> Vec3:
        return self.plugin.slave_extension()


def make_scheme(settings: SchemeSettings, model: PhantomOmni, torque_limit: Vec3 | None) -> CompiledScheme:
    """The scheme ``settings.name`` names, built for one side, as the cores hold it."""
    scheme = scheme_class(settings.name)(settings, model, torque_limit)
    return scheme if isinstance(scheme, CompiledScheme) else InterpretedScheme(scheme)
