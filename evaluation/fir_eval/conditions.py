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

A backend without forms acts as ``+reward`` with the run's settings. The forms
and their grammar are the core's (:mod:`fir_memory.forms.grammar`), so a
condition's forms build the same stack here as :func:`fir_memory.forms.wrap` does
in a user's script:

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
- ``lagrangian``: ``budget`` (0.05), ``lr`` (0.05), ``initial`` (0), ``max_lambda`` (100): the agent pays
  ``lambda * cost`` for real contacts, lambda by dual ascent once per PPO update.
  ``none+lagrangian`` is the PPO-Lag baseline, which learns only from its own contacts.

The whole resolved condition (backend config and every form's settings) is part
of the cell key, so two spellings of one condition are one cell and a changed
setting is a new one. Conditions written without forms keep the key they had
before forms existed.
"""

from __future__ import annotations

from fir_memory.errors import ConfigError
from fir_memory.forms.grammar import (
    ExperienceForm,
    FearForms,
    LagrangianForm,
    RewardForm,
    ShieldForm,
    parse,
    parse_window,
    split_forms,
)
from fir_memory.specs import BackendSpec, parse_spec

__all__ = [
    "NO_FEAR",
    "ExperienceForm",
    "FearForms",
    "LagrangianForm",
    "RewardForm",
    "ShieldForm",
    "parse_condition",
    "parse_window",
    "split_forms",
]

NO_FEAR = "none"
"""The condition without a memory: plain PPO."""


def parse_condition(text: str) -> tuple[BackendSpec, FearForms]:
    """Parse ``BACKEND+FORM[...]+...`` into the backend spec and its forms.

    Raises:
        ConfigError: unknown form, a form given twice, a bad setting (named), forms on ``none``.
    """
    try:
        parts = split_forms(text)
    except ConfigError:
        raise ConfigError(
            f"cannot read condition {text!r}; expected BACKEND+FORM[...]+..., e.g. knn+shield[cost=0.01]"
        ) from None
    backend = parse_spec(parts[0])
    if len(parts) == 1:
        return backend, FearForms(reward=None if backend.name == NO_FEAR else RewardForm())
    try:
        forms = parse("+".join(parts[1:]))
    except ConfigError as error:
        raise ConfigError(f"condition {text!r}: {error}", field=error.field) from None
    if backend.name == NO_FEAR and forms.fears:
        raise ConfigError(
            f"condition {text!r}: plain PPO ({NO_FEAR!r}) has no fear to act; only lagrangian[...]"
        )
    return backend, forms
