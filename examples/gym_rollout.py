"""Rollouts of the Gymnasium environment ``OffsetQuadLoad-v0``.

The default action is a residual on top of the offset controller C_O: the zero action
flies C_O alone, so it is the baseline any learned residual must beat. The vector
environment steps all copies with one Rust batch call per substep.

    python examples/gym_rollout.py [--quick]
"""

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import offsetquad as oq
import offsetquad.envs  # noqa: F401  (registers OffsetQuadLoad-v0)


def episode(env: gym.Env, policy, seed: int):
    obs, info = env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total, steps = total + reward, steps + 1
        if terminated or truncated:
            return total, steps, terminated, info


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", default=bool(os.environ.get("OFFSETQUAD_QUICK")))
    args = ap.parse_args()
    steps = 100 if args.quick else 1000               # 1 s or 10 s at 100 Hz

    env = gym.make("OffsetQuadLoad-v0", max_episode_steps=steps)
    print("observation", env.observation_space.shape, "action", env.action_space.shape)
    zero = lambda obs: np.zeros(4, dtype=np.float32)  # noqa: E731
    rng = np.random.default_rng(0)
    noise = lambda obs: rng.uniform(-1, 1, 4).astype(np.float32)  # noqa: E731
    for name, policy in [("C_O alone (zero residual)", zero), ("random residual", noise)]:
        ret, n, crashed, info = episode(env, policy, seed=0)
        print(f"{name:26s} return {ret:8.2f} over {n} steps, "
              f"{'crashed' if crashed else 'ran to the time limit'}, final |e_x| {info['load_error']:.3f} m")

    direct = gym.make("OffsetQuadLoad-v0", action_mode="direct", trajectory=oq.Hover((0, 0, 0)),
                      initial_state="hover", max_episode_steps=steps)
    ret, n, crashed, _ = episode(direct, zero, seed=0)
    print(f"{'direct, hover input':26s} return {ret:8.2f} over {n} steps")

    n_envs = 8 if args.quick else 64
    envs = gym.make_vec("OffsetQuadLoad-v0", num_envs=n_envs, max_episode_steps=steps)
    obs, _ = envs.reset(seed=0)
    t0 = time.perf_counter()
    returns = np.zeros(n_envs)
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = envs.step(np.zeros((n_envs, 4), np.float32))
        returns += reward
    rate = n_envs * steps / (time.perf_counter() - t0)
    print(f"vector env, {n_envs} copies: mean return {returns.mean():.2f}, {rate:,.0f} env-steps/s")
    envs.close()


if __name__ == "__main__":
    main()
