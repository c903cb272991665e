"""Roll out one of our locomotion actors in MuJoCo: a `battle` victim (`actor.safetensors`, the
PyTorch layout `trunk.{0,2,...}` of ReLU layers whose last one gives the mean and log-std) run
deterministically (tanh of the mean) in Gymnasium's HalfCheetah / Walker2d (v5 if installed,
else v4). Its return beside `battle eval` of the same actor on our simulator says whether a
policy learned here transfers to MuJoCo (docs/envs.md §6).

    pip install mujoco gymnasium safetensors numpy
    python crates/envs/tools/mujoco_rollout.py ACTOR_DIR {half-cheetah|walker2d} [EPISODES]

ACTOR_DIR holds `actor.safetensors` (a shipped victim, or a train-victim run's `victim/`).
Episode k resets with seed k; default 10 episodes.
"""

import sys

import gymnasium as gym
import numpy as np
from safetensors.numpy import load_file

ENVS = {"half-cheetah": "HalfCheetah", "walker2d": "Walker2d"}


def make(name):
    for version in ("v5", "v4"):
        try:
            return gym.make(f"{name}-{version}"), version
        except Exception:  # noqa: BLE001 - an older or newer Gymnasium lacks one of them
            continue
    raise RuntimeError(f"no {name} in this Gymnasium")


def actor(path):
    weights = load_file(f"{path}/actor.safetensors")
    layers = sorted(
        {int(k.split(".")[1]) for k in weights if k.startswith("trunk.")}
    )

    def act(obs):
        x = obs.astype(np.float32)
        for i, layer in enumerate(layers):
            x = weights[f"trunk.{layer}.weight"] @ x + weights[f"trunk.{layer}.bias"]
            if i + 1 < len(layers):
                x = np.maximum(x, 0.0)
        mean = x[: x.shape[0] // 2]
        return np.tanh(mean)

    return act


def main():
    if len(sys.argv) < 3 or sys.argv[2] not in ENVS:
        sys.exit(__doc__)
    path, task = sys.argv[1], sys.argv[2]
    episodes = int(sys.argv[3]) if len(sys.argv) > 3 else 10
    env, version = make(ENVS[task])
    act = actor(path)
    returns, lengths, speeds = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        ret, length, done, x0 = 0.0, 0, False, env.unwrapped.data.qpos[0]
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            ret += reward
            length += 1
            done = terminated or truncated
        returns.append(ret)
        lengths.append(length)
        speeds.append((env.unwrapped.data.qpos[0] - x0) / (length * env.unwrapped.dt))
    print(
        f"{ENVS[task]}-{version} ({episodes} episodes): return {np.mean(returns):.1f} ± "
        f"{np.std(returns):.1f}, length {np.mean(lengths):.1f}, "
        f"mean x velocity {np.mean(speeds):.2f} m/s"
    )


if __name__ == "__main__":
    main()
