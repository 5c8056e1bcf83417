"""Fear wrappers in three flavours with the same class names (as gymnasium's ``wrappers`` and ``.vector``).

- :mod:`fir_memory.wrappers.env`: one gymnasium environment (``gymnasium.Wrapper``);
- :mod:`fir_memory.wrappers.sb3`: a stable-baselines3 ``VecEnv`` (needs the ``sb3`` extra);
- :mod:`fir_memory.wrappers.vector`: a gymnasium ``VectorEnv``.

Each exports ``FearSignal``, ``FearReward``, ``FearShield``, ``FearExperience`` and
``FearLagrangian``; the rules they apply live in :mod:`fir_memory.forms`, and
:func:`fir_memory.forms.wrap` builds a whole stack from a spec. The flavours are
imported on demand, so that ``import fir_memory.wrappers.env`` needs no
stable-baselines3.
"""
