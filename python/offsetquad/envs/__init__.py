"""Gymnasium environments of offsetquad; importing this module registers them.

* ``OffsetQuadLoad-v0`` — :class:`OffsetQuadLoadEnv`: a quadrotor carrying a load on a
  cable hung from an offset point, tracking a desired load trajectory; actions are thrust
  and moment, or a residual on top of the offset controller C_O (the default).
* ``gym.make_vec("OffsetQuadLoad-v0", num_envs=N)`` — :class:`OffsetQuadLoadVectorEnv`, N
  copies stepped by one Rust batch call per substep.

::

    import gymnasium as gym
    env = gym.make("offsetquad.envs:OffsetQuadLoad-v0")        # imports and registers
    envs = gym.make_vec("OffsetQuadLoad-v0", num_envs=64)     # after the import above

Keywords of ``gym.make`` / ``gym.make_vec`` go to the environment (``params``,
``trajectory``, ``action_mode``, ``dt``, ...; see :mod:`offsetquad.envs.offset_quad_load`).
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from .offset_quad_load import MAX_EPISODE_STEPS, OffsetQuadLoadEnv
from .vector import OffsetQuadLoadVectorEnv

__all__ = ["OffsetQuadLoadEnv", "OffsetQuadLoadVectorEnv", "ENV_ID"]

ENV_ID = "OffsetQuadLoad-v0"

if ENV_ID not in registry:
    # spec.max_episode_steps: gym.make adds TimeLimit(1000) (or the max_episode_steps given to
    # it), and the env made so leaves truncation to it; gym.make_vec's env truncates itself
    # at the same default.
    register(id=ENV_ID, entry_point="offsetquad.envs.offset_quad_load:OffsetQuadLoadEnv",
             vector_entry_point="offsetquad.envs.vector:OffsetQuadLoadVectorEnv",
             max_episode_steps=MAX_EPISODE_STEPS)

del annotations  # the __future__ import's name, not part of the package
