"""The controller registry: name -> (config section dataclass, its rules, factory, settable
gains). Config loading (`host_daemon.config`), the CLI's `--controller` choices, the MQTT
command schema (`host_daemon.commands`) and `host_daemon.integration.apply_gains` all read it.

Adding a controller is one module (its config dataclass, rules, class and a `register` call)
plus the import that runs that call; see `tests/fixtures/sample_controller.py`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, overload

from host_daemon.rules import Rule

if TYPE_CHECKING:
    from host_daemon.control import ArmState

Vec4 = tuple[float, float, float, float]

#: the gain names a GAINS command may carry (host_daemon.commands.GainsCommand); a
#: controller's settable gains map some of them onto fields of its config section
GAIN_NAMES = ("k_cp", "k_ci", "k_tp", "k_lambda")


class Controller(Protocol):
    """The outer loop's controller: one output per cycle, for the board mode it drives."""

    #: protocol Mode the board must be in for this controller's frames (TORQUE or VELOCITY)
    board_mode: int
    #: the controller's config section (its gains); replaced whole by `Daemon.set_gains`
    cfg: Any
    #: the configuration error (e_x, e_y) its last `update` used (its [loop] error_form)
    error: tuple[float, float]

    def reset(self, state: ArmState) -> None:
        """Begin from `state` (integrals cleared, references taken)."""

    def update(self, state: ArmState, theta_d: float, phi_d: float, dt_s: float) -> Vec4:
        """Tendon torques (N*m, TORQUE) or motor velocities (rad/s, VELOCITY) for the target."""
        ...


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller."""

    name: str
    #: one line for the docs and the MQTT schema, e.g. "eq. 23 + eq. 25"
    description: str
    #: the frozen dataclass of its config section `[name]`
    config_cls: type[Any]
    #: one rule per field of config_cls (host_daemon.config.RULES includes them)
    rules: Mapping[str, Rule]
    #: builds the controller from the whole DaemonConfig (its section: cfg.controllers[name])
    factory: Callable[[Any], Controller]
    #: settable gain (a GAIN_NAMES entry) -> field of config_cls
    gains: Mapping[str, str] = field(default_factory=dict)
    #: cross-section checks: (its section, the DaemonConfig) -> error messages (no source)
    checks: Callable[[Any, Any], Sequence[str]] = lambda section, cfg: ()
    #: the default section values (default_config.toml holds the built-ins' own)
    defaults: Mapping[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, ControllerSpec] = {}
_HOOKS: list[Callable[[], None]] = []


def register(spec: ControllerSpec) -> ControllerSpec:
    """Adds `spec` (ValueError on a name taken or a spec that does not add up)."""
    if spec.name in _REGISTRY:
        raise ValueError(f"controller {spec.name!r} is registered already")
    fields_ = set(getattr(spec.config_cls, "__dataclass_fields__", {}))
    if set(spec.rules) != fields_:
        raise ValueError(f"controller {spec.name!r}: rules {sorted(spec.rules)} do not match "
                         f"the fields of {spec.config_cls.__name__} {sorted(fields_)}")
    bad = [g for g, f in spec.gains.items() if g not in GAIN_NAMES or f not in fields_]
    if bad:
        raise ValueError(f"controller {spec.name!r}: settable gains {bad} are not gain names "
                         f"({', '.join(GAIN_NAMES)}) mapped onto config fields")
    _REGISTRY[spec.name] = spec
    _changed()
    return spec


def unregister(name: str) -> None:
    """Removes a registered controller (tests)."""
    del _REGISTRY[name]
    _changed()


def on_change(hook: Callable[[], None]) -> None:
    """`hook()` after every register/unregister (e.g. the MQTT schema refreshes its enum)."""
    _HOOKS.append(hook)


def _changed() -> None:
    for hook in _HOOKS:
        hook()


def get(name: str) -> ControllerSpec:
    """The spec of `name` (ValueError naming the known ones)."""
    spec = _REGISTRY.get(name)
    if spec is None:
        raise ValueError(f"unknown controller {name!r} ({', '.join(_REGISTRY)})")
    return spec


def specs() -> list[ControllerSpec]:
    return list(_REGISTRY.values())


def names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def make(name: str, cfg: Any) -> Controller:
    """A new controller `name` for the DaemonConfig `cfg`."""
    return get(name).factory(cfg)


class Names(Sequence[str]):
    """A live, read-only view of the registered names (argparse `choices`, config rules)."""

    def __len__(self) -> int:
        return len(_REGISTRY)

    @overload
    def __getitem__(self, i: int) -> str: ...
    @overload
    def __getitem__(self, i: slice) -> Sequence[str]: ...

    def __getitem__(self, i: int | slice) -> str | Sequence[str]:
        return names()[i]

    def __iter__(self) -> Iterator[str]:
        return iter(names())

    def __contains__(self, x: object) -> bool:
        return x in _REGISTRY

    def __repr__(self) -> str:
        return repr(names())


NAMES = Names()
