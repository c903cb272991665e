"""MuJoCo anchor for `half-cheetah` and `walker2d`: a uniform random policy's return and
episode length in Gymnasium's HalfCheetah / Walker2d (v4 if the installed Gymnasium has it,
else v5), and the raw step speed, on this machine. Compare with
`cargo run -p envs --release --example locomotion_random`.

    pip install mujoco gymnasium
    python crates/envs/tools/mujoco_anchor.py [EPISODES]      # default 100

Episode k resets with seed k; its actions come from NumPy's generator seeded with 1000 + k.
"""

import sys
import time

import gymnasium as gym
import numpy as np


def make(name):
    for version in ("v4", "v5"):
        try:
            return gym.make(f"{name}-{version}"), version
        except Exception:  # noqa: BLE001 - an older or newer Gymnasium lacks one of them
            continue
    raise RuntimeError(f"no {name} in this Gymnasium")


def main():
    episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    print(f"gymnasium {gym.__version__}")
    print("task              episodes  return mean ± std    length mean ± std  steps/s")
    for name in ("HalfCheetah", "Walker2d"):
        env, version = make(name)
        low, high = env.action_space.low, env.action_space.high
        returns, lengths, steps = [], [], 0
        t0 = time.perf_counter()
        for k in range(episodes):
            rng = np.random.default_rng(1000 + k)
            env.reset(seed=k)
            ret, length, done = 0.0, 0, False
            while not done:
                action = rng.uniform(low, high).astype(np.float32)
                _, reward, terminated, truncated, _ = env.step(action)
                ret += reward
                length += 1
                done = terminated or truncated
            returns.append(ret)
            lengths.append(length)
            steps += length
        secs = time.perf_counter() - t0
        r, n = np.array(returns), np.array(lengths)
        print(
            f"{name + '-' + version:<17} {episodes:>8}  {r.mean():9.1f} ± {r.std():<8.1f}"
            f"  {n.mean():7.1f} ± {n.std():<6.1f}  {steps / secs:.0f}"
        )
        # Raw speed: steps of the bare MuJoCo env (no wrappers' checks), resets excluded.
        raw = env.unwrapped
        raw.reset(seed=0)
        rng = np.random.default_rng(0)
        actions = rng.uniform(low, high, size=(20_000, len(low)))
        t0 = time.perf_counter()
        for a in actions:
            raw.step(a)
        print(f"  raw {name}: {len(actions) / (time.perf_counter() - t0):.0f} steps/s (no resets)")


if __name__ == "__main__":
    main()
