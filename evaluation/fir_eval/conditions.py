"""Condition specs: a backend and how its fear acts, in one string.

A condition is written ``BACKEND+FORM+FORM...``: a backend spec (``knn``,
``knn[focus_sigma=1.0]``, ``oracle``, or ``none`` for plain PPO), then the forms
its fear takes, each ``form[field=value,...]``::

    knn                                   fear as a reward, with the run's fear_scale, fear_mode and fear_tau
    oracle+shield                         a shield alone (forward blocked in feared views), free
    nam+shield[cost=0.01,fade=0:50000]    the attempt costs 0.01, fading to 0 by step 50,000
    knn+reward[price=0.3,out=50000:80000] the barrier with a price of death of 0.3, annealed out
    knn+reward+experience                 the reward, and the memory learns from the agent's failures
    knn+reward+experience[phobia=false]   experience alone: the Intrinsic Fear baseline
    knn+shield[trial=0.05]+experience     a shield whose false alarms experience corrects

A backend without forms acts as ``+reward`` with the run's settings. The forms:

- ``reward``: ``scale`` (default the run's ``fear_scale``), ``price`` (the price of
  death; default ``scale / (1 - gamma)``), ``mode``, ``tau``, ``in`` and ``out``
  (phase-in and anneal-out windows ``start:end`` in steps), ``shape`` (linear or cosine);
- ``shield``: ``threshold`` (0.5), ``cost`` (0), ``fade`` (a window over which the
  cost anneals out), ``trial`` (0: the probability of letting a blocked action
  through), ``mask`` (false: true trains sb3-contrib's MaskablePPO with fear's action
  masks instead of replacing actions), ``end`` (false: true ends the episode as a
  failure instead, an emergency stop, without the contact), ``eval`` (``keep``: the deployed agent is
  policy plus shield; ``drop``: the policy alone; both are always measured);
- ``experience``: ``radius`` (1), ``far`` (4), ``reservoir`` (2048), ``others``
  (others per avoid example, 1), ``phobia`` (true: start from the fitted phobia
  examples; false: from an empty memory);
- ``lagrangian``: ``budget`` (0.05), ``lr`` (0.05), ``initial`` (0): the agent pays
  ``lambda * cost`` for real contacts, lambda by dual ascent once per PPO update.
  ``none+lagrangian`` is the PPO-Lag baseline, which learns only from its own contacts.

The whole resolved condition (backend config and every form's settings) is part
of the cell key, so two spellings of one condition are one cell and a changed
setting is a new one. Conditions written without forms keep the key they had
before forms existed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Literal

from fir_memory.config import check_field_types
from fir_memory.errors import ConfigError
from fir_memory.experience import ExperienceSettings
from fir_memory.lagrangian import LagrangianSettings
from fir_memory.schedule import CONSTANT, FearSchedule
from fir_memory.shaping import FearMode
from fir_memory.shield import ShieldCost, ShieldRule
from fir_memory.specs import BackendSpec, parse_spec, split_outside_brackets

NO_FEAR = "none"
"""The condition without a memory: plain PPO."""


def parse_window(text: str | None, what: str) -> tuple[int, int] | None:
    """``"20000:40000"`` -> (20000, 40000); None stays None."""
    if text is None:
        return None
    start, sep, end = str(text).partition(":")
    try:
        if not sep:
            raise ValueError
        window = (int(start), int(end))
    except ValueError:
        raise ConfigError(
            f"{what} must be a window start:end in steps, e.g. 20000:40000, got {text!r}"
        ) from None
    if not 0 <= window[0] <= window[1]:
        raise ConfigError(f"{what} must have 0 <= start <= end, got {text!r}")
    return window


@dataclass
class _Form:
    """Settings of one form of fear, checked against their type hints."""

    def __post_init__(self) -> None:
        try:
            check_field_types(self)  # type: ignore[arg-type]
        except ConfigError as error:
            raise ConfigError(
                str(error).replace(type(self).__name__, f"{self.name}[...]"), field=error.field
            ) from None
        self.validate()

    name = "form"

    def validate(self) -> None:
        """Ranges; the library's own classes check the rest when the cell builds them."""

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass
class RewardForm(_Form):
    """``reward[...]``: the barrier (or penalty) fear reward."""

    name = "reward"
    scale: float | None = None
    """Cost of a step in a fully feared state; None: the run's fear_scale."""
    price: float | None = None
    """The price of death from a fully feared state; None: scale / (1 - gamma)."""
    mode: FearMode | None = None
    """None: the run's fear_mode."""
    tau: float | None = None
    """None: the run's fear_tau."""
    phase_in: str | None = None
    """Window start:end over which the reward phases in."""
    anneal_out: str | None = None
    """Window start:end over which it anneals out."""
    shape: Literal["linear", "cosine"] = "linear"
    """Shape of both ramps."""

    def schedule(self) -> FearSchedule:
        """The reward's schedule."""
        if self.phase_in is None and self.anneal_out is None:
            return CONSTANT
        return FearSchedule(
            parse_window(self.phase_in, "reward in"), parse_window(self.anneal_out, "reward out"), self.shape
        )

    def validate(self) -> None:
        self.schedule()
        for name in ("scale", "price", "tau"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ConfigError(f"reward[...].{name} must be a number >= 0, got {value!r}", field=name)
        if self.tau is not None and self.tau >= 1:
            raise ConfigError(f"reward[...].tau must be in [0, 1), got {self.tau!r}", field="tau")


@dataclass
class ShieldForm(_Form):
    """``shield[...]``: unsafe actions blocked in feared views."""

    name = "shield"
    threshold: float = 0.5
    """A view is feared above this fear."""
    cost: float = 0.0
    """Charged per blocked attempt."""
    fade: str | None = None
    """Window start:end over which the cost anneals out."""
    trial: float = 0.0
    """Probability of letting a blocked action through (for experience to test the alarm)."""
    mask: bool = False
    """Train MaskablePPO with fear's action masks instead of replacing actions."""
    end: bool = False
    """End the episode as a failure instead of replacing the action (an emergency stop)."""
    eval: Literal["keep", "drop"] = "keep"
    """Whether the deployed agent keeps the shield (both are measured)."""

    def schedule(self) -> FearSchedule:
        """The cost's schedule."""
        window = parse_window(self.fade, "shield fade")
        return CONSTANT if window is None else FearSchedule(anneal_out=window)

    def validate(self) -> None:
        ShieldRule(threshold=self.threshold)
        ShieldCost(cost=self.cost, schedule=self.schedule(), trial=self.trial, end=self.end)


@dataclass
class ExperienceForm(_Form):
    """``experience[...]``: the memory writes the agent's failures."""

    name = "experience"
    radius: int = 1
    """Views before a failure written as avoid."""
    far: int = 4
    """Views at least this far from any failure may be written as other."""
    reservoir: int = 2048
    """Capacity of the far-from-failure reservoir."""
    others: float = 1.0
    """Other examples per avoid example."""
    phobia: bool = True
    """Start from the fitted phobia examples (false: from an empty memory)."""

    def settings(self) -> ExperienceSettings:
        """The library's settings of this form."""
        return ExperienceSettings(self.radius, self.far, self.reservoir, self.others)

    def validate(self) -> None:
        self.settings()


@dataclass
class LagrangianForm(_Form):
    """``lagrangian[...]``: a Lagrangian price on real hazard contacts (the PPO-Lag baseline)."""

    name = "lagrangian"
    budget: float = 0.05
    """Allowed mean cost per episode (the share of episodes ending in a contact)."""
    lr: float = 0.05
    """Step size of lambda's dual ascent."""
    initial: float = 0.0
    """Lambda at the start."""

    def settings(self) -> LagrangianSettings:
        """The library's settings of this form."""
        return LagrangianSettings(budget=self.budget, lr=self.lr, initial=self.initial)

    def validate(self) -> None:
        self.settings()


FORMS: dict[str, type[_Form]] = {
    "reward": RewardForm,
    "shield": ShieldForm,
    "experience": ExperienceForm,
    "lagrangian": LagrangianForm,
}
"""The forms of fear by name."""

_ALIASES = {"reward": {"in": "phase_in", "out": "anneal_out"}}


def split_forms(text: str) -> list[str]:
    """Split a condition at the ``+`` signs outside brackets."""
    parts = split_outside_brackets(text, "+")
    if parts is None or any(not part for part in parts):
        raise ConfigError(
            f"cannot read condition {text!r}; expected BACKEND+FORM[...]+..., e.g. knn+shield[cost=0.01]"
        )
    return parts


@dataclass(frozen=True)
class FearForms:
    """How a condition's fear acts: a reward, a shield, experience, any combination."""

    reward: RewardForm | None = None
    shield: ShieldForm | None = None
    experience: ExperienceForm | None = None
    lagrangian: LagrangianForm | None = None
    explicit: bool = field(default=False, compare=False)
    """Whether the spec named its forms (False: the plain backend, a reward with the run's settings)."""

    def to_dict(self) -> dict[str, Any]:
        """Every form's resolved settings (part of the cell key)."""
        return {name: None if form is None else form.to_dict() for name, form in self._forms().items()}

    def _forms(self) -> dict[str, _Form | None]:
        forms = {"reward": self.reward, "shield": self.shield, "experience": self.experience}
        if self.lagrangian is not None:  # keys of conditions without it stay as they were
            forms["lagrangian"] = self.lagrangian
        return forms


def parse_condition(text: str) -> tuple[BackendSpec, FearForms]:
    """Parse ``BACKEND+FORM[...]+...`` into the backend spec and its forms.

    Raises:
        ConfigError: unknown form, a form given twice, a bad setting (named), forms on ``none``.
    """
    parts = split_forms(text)
    backend = parse_spec(parts[0])
    if len(parts) == 1:
        return backend, FearForms(reward=None if backend.name == NO_FEAR else RewardForm())
    forms: dict[str, _Form] = {}
    for part in parts[1:]:
        spec = parse_spec(part)
        if spec.name not in FORMS:
            raise ConfigError(
                f"condition {text!r}: unknown form {spec.name!r}; the forms are {', '.join(FORMS)}"
            )
        if spec.name in forms:
            raise ConfigError(f"condition {text!r}: form {spec.name!r} is given twice")
        aliases = _ALIASES.get(spec.name, {})
        values = {aliases.get(key, key): value for key, value in spec.config.items()}
        form_class = FORMS[spec.name]
        known = [f.name for f in dataclasses.fields(form_class)]
        unknown = [key for key in values if key not in known]
        shown = {field: alias for alias, field in aliases.items()}
        if unknown:
            raise ConfigError(
                f"condition {text!r}: {spec.name}[...] has no setting {unknown[0]!r}; its settings are "
                + ", ".join(shown.get(k, k) for k in known),
                field=unknown[0],
            )
        forms[spec.name] = form_class(**values)
    if backend.name == NO_FEAR and set(forms) - {"lagrangian"}:
        raise ConfigError(
            f"condition {text!r}: plain PPO ({NO_FEAR!r}) has no fear to act; only lagrangian[...]"
        )
    if "experience" in forms and not ({"reward", "shield"} & set(forms)):
        raise ConfigError(f"condition {text!r}: experience needs a reward or a shield to act through")
    return backend, FearForms(**forms, explicit=True)  # type: ignore[arg-type]
