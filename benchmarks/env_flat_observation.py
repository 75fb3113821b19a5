"""Cost of the flat ``"observation"`` key (#14): env step time without it, with it, and with it alone.

For WheeledEnv (P1, ``p1_complex``) and SoccerEnv (P0 world, primitive level), N robots, a fixed
action (no policy cost), three settings (``flat_observation`` False, True, "only"), two measures
per setting, each the median of ``--repeats`` runs of T steps, the settings alternating: ``_step`` (the env's own step, what a collector pays inside
TorchRL's bookkeeping) and ``rollout`` (TorchRL's ``rollout``, which also carries the extra key
through ``step_mdp`` and stacks it), in microseconds per env step (all N robots); and the flatten
call alone (``spaces.flatten`` on one step's observation).

    OMP_NUM_THREADS=1 python benchmarks/env_flat_observation.py --num-envs 4096 --steps 50
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


def _rollout_us(env, steps: int, action: torch.Tensor) -> float:
    def policy(td):
        td["action"] = action
        return td

    t0 = time.perf_counter()
    env.rollout(steps, policy, break_when_any_done=False)
    return (time.perf_counter() - t0) / steps * 1e6


def _step_us(env, steps: int, action: torch.Tensor) -> float:
    td = env.reset()
    td["action"] = action
    t0 = time.perf_counter()
    for _ in range(steps):
        env._step(td)
    return (time.perf_counter() - t0) / steps * 1e6


def _flatten_us(fn, repeats: int = 200) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    N, T = args.num_envs, args.steps

    from fuzzyrl.envs import SoccerEnv, WheeledEnv
    from fuzzyrl.envs.legged import p0_config
    from fuzzyrl.envs.legged import spaces as lsp
    from fuzzyrl.envs.wheeled import spaces as wsp

    cases = {
        "wheeled_p1": (
            lambda flat: WheeledEnv("p1_complex", num_envs=N, max_steps=10**6, flat_observation=flat),
            torch.full((N, 2), 0.05),
        ),
        "soccer_primitive": (
            lambda flat: SoccerEnv(p0_config(), num_envs=N, flat_observation=flat),
            torch.zeros(N, dtype=torch.int64),
        ),
    }
    print(f"N={N} T={T} repeats={args.repeats} threads={torch.get_num_threads()}")
    for name, (make, action) in cases.items():
        envs = {flat: make(flat) for flat in (False, True, "only")}
        for env in envs.values():
            _rollout_us(env, 3, action)  # warm up (kernels compiled, caches)
        times = {f: [] for f in envs}
        steps = {f: [] for f in envs}
        for _ in range(args.repeats):
            for flat, env in envs.items():
                steps[flat].append(_step_us(env, T, action))
                times[flat].append(_rollout_us(env, T, action))
        off, on, alone = (statistics.median(times[f]) for f in envs)
        s_off, s_on, s_alone = (statistics.median(steps[f]) for f in envs)
        env = envs[True]
        if name.startswith("wheeled"):
            obs = wsp.observe(env._keys, env.sim.state)
            flat_us = _flatten_us(lambda obs=obs, keys=env._keys: wsp.flatten(obs, keys))
        else:
            obs = lsp.observe(env.sim, torch.ones(N, 1, dtype=torch.int64), env._obs_keys)
            flat_us = _flatten_us(lambda obs=obs, keys=env._obs_keys: lsp.flatten(obs, keys))
        D = env.observation_spec["observation"].shape[-1]
        print(
            f"{name}: D={D}; _step: keys {s_off:.0f} us, keys + flat {s_on:.0f} us ({s_on - s_off:+.0f}), "
            f"flat only {s_alone:.0f} us ({s_alone - s_off:+.0f}); rollout: keys {off:.0f} us, keys + flat {on:.0f} us "
            f"({100 * (on - off) / off:+.1f} %), flat only {alone:.0f} us ({100 * (alone - off) / off:+.1f} %); "
            f"flatten alone {flat_us:.0f} us\n  _step runs: {dict((str(f), [round(v) for v in r]) for f, r in steps.items())}"
            f"\n  rollout runs: {dict((str(f), [round(v) for v in r]) for f, r in times.items())}"
        )


if __name__ == "__main__":
    main()
