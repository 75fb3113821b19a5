"""P1 ablation arms in ONE batch: several ``fuzzyrl train`` runs of the on-line FCS stepped together.

An arm is ``NAME:CONFIG[:KEY=VALUE,KEY=VALUE,...]``: a P1 config file and the overrides
``fuzzyrl train CONFIG KEY=VALUE ...`` would take (``fcs.min_backing=0.25``, ``fcs.side_l1=0.3``,
``seeds=8``). Learner *i* of an arm has member id *i* of its config (``first_learner + i``), so it
gets the same sensor and motion noise, start jitter, map and GA random stream as learner *i* of
the arm's own ``fuzzyrl train`` run, and learns exactly the same (checked in
``tests/trainers/test_p1_arms.py``). Batching saves wall time on a small box: the simulator and,
where arms differ only in per-learner fields (:data:`~fuzzyrl.algorithms.online_fcs.PER_LEARNER`),
the learner are stepped once for all.

Shapes: ``P`` = the arms' learners together; one :class:`~fuzzyrl.envs.wheeled.WheeledSim` of
``P`` robots, the arms side by side (robot rows ``[P]``); arms whose other :class:`FCSParams` fields
(``min_backing``, ``max_backing``, ...) and ``initial`` agree share one :class:`OnlineFCS` over a
contiguous slice of rows ``[P_g]``. The arms must agree on the world keys (``seed``, ``noise``,
``start_jitter``, ``device``).

Units: ``STEPS`` are 0.1 s control steps (100 000 = 166.7 simulated minutes); generations are GA
generations (P1's iterations); minutes are simulated minutes. Per arm: escaped learners, GA
generations of the escaped ones (mean ± sd, median), simulated minutes to escape, situations and
LTM hits per learner (all learners), and against the reference arm (``--reference``, default the
first) Fisher's exact test on the escape share and two-sided Mann-Whitney U on the generations
(escaped learners only, and all learners with the non-escapers ranked last).

    python benchmarks/p1_arms.py OUT STEPS ARM [ARM ...] [--reference NAME]

writes ``OUT/results.json`` and ``OUT/results.md`` (every arm), and per arm ``OUT/NAME/results.json``,
``results.md`` and ``checkpoints/last.pt`` (the learned consequents, for ``trainers.online_fcs.evaluate``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm import tqdm

from fuzzyrl.algorithms.online_fcs import DONE, Observation, OnlineFCS, p1_hflc
from fuzzyrl.algorithms.online_fcs.learner import PER_LEARNER, WRONG_TURN, side_reach
from fuzzyrl.config import load_config, read_preset, resolve_paths
from fuzzyrl.runs import RunDir, atomic_write_text, save_checkpoint
from fuzzyrl.trainers import online_fcs as T

WORLD_KEYS = ("seed", "noise", "start_jitter", "device")
"""config keys every arm of a batch must share (one simulator, one start jitter)"""
GROUP_KEYS = ("initial",)
"""config keys besides the shared FCSParams fields that must agree within one learner group"""


@dataclass(eq=False)
class Arm:
    name: str
    config_file: str
    overrides: list[str]
    config: T.Config
    rows: slice | None = None
    """the arm's robots in the batch (set by :func:`build`)"""

    @property
    def command(self) -> str:
        """The ``fuzzyrl train`` run this arm equals."""
        return " ".join(["fuzzyrl train", self.config_file, *self.overrides])


def parse_arm(text: str, steps: int) -> Arm:
    """``NAME:CONFIG[:K=V,K=V]`` -> :class:`Arm` (commas inside ``[...]`` belong to a value)."""
    name, _, rest = text.partition(":")
    config_file, _, kv = rest.partition(":")
    if not name or not config_file:
        raise SystemExit(f"arm {text!r}: expected NAME:CONFIG[:KEY=VALUE,...]")
    overrides = [f"steps={steps}", *filter(None, re.split(r",(?![^\[]*\])", kv))]
    preset = resolve_paths(read_preset(config_file), T.PATH_KEYS, Path(config_file).parent)
    preset.pop("trainer", None)
    config = load_config(T.Config, preset, overrides)
    T.validate(config)
    if getattr(config, "curriculum", False):
        raise SystemExit(f"arm {name}: curriculum runs are not batched here (run them with fuzzyrl train)")
    return Arm(name, config_file, overrides, config)


def shared_params(fcs) -> tuple:
    """The FCSParams fields one OnlineFCS holds for all its learners (``side_default`` is
    resolved into the per-learner ``side_l1``, ``side_l2``)."""
    return tuple((f.name, getattr(fcs, f.name)) for f in dataclasses.fields(fcs)
                 if f.name not in PER_LEARNER and f.name != "side_default")


def per_learner_values(arm: Arm, robot) -> dict[str, torch.Tensor]:
    """``{field: [n]}`` the arm's per-learner FCSParams, as ``trainers.online_fcs.build_learner``
    sets them (pm, pc, length_factor from the learner's sweep cell; the rest from ``fcs``)."""
    cfg = arm.config
    members = cfg.members()
    side = side_reach(cfg.fcs.side_default, robot.width, robot.length)
    out = T.sweep_values(cfg, members)
    for key in PER_LEARNER:
        if key not in out:
            v = getattr(cfg.fcs, key)
            v = side if key in ("side_l1", "side_l2") and v is None else v
            v = WRONG_TURN.index(v) if key == "wrong_turn" else v
            out[key] = torch.tensor([v] * len(members))
    return out


@dataclass(eq=False)
class Group:
    """Arms sharing one OnlineFCS: ``rows`` its contiguous robots, ``learner`` over them."""

    arms: list[Arm]
    rows: slice
    learner: OnlineFCS
    first_solve: torch.Tensor  # [P_g] bool: stop once the first situation is solved
    max_generations: torch.Tensor  # [P_g] long (0: no limit)


def build(arms: list[Arm]):
    """The simulator of every arm's robots and the learner groups over them."""
    from fuzzyrl.envs.wheeled import WheeledSim

    cfg0 = arms[0].config
    for arm in arms[1:]:
        for key in WORLD_KEYS:
            if getattr(arm.config, key) != getattr(cfg0, key):
                raise SystemExit(f"arm {arm.name}: {key} differs from arm {arms[0].name}'s (one batch shares it)")
    # group arms (stable order), then lay the robots out group by group, arm by arm
    keyed: dict[tuple, list[Arm]] = {}
    for arm in arms:
        key = (shared_params(arm.config.fcs), tuple(getattr(arm.config, k) for k in GROUP_KEYS))
        keyed.setdefault(key, []).append(arm)
    ordered = [arm for group in keyed.values() for arm in group]
    maps = list(dict.fromkeys(m for arm in ordered for m in arm.config.maps))
    members, map_id, start = [], [], 0
    for arm in ordered:
        ids = arm.config.members()
        arm.rows = slice(start, start + len(ids))
        start += len(ids)
        members.append(ids)
        map_id.append(torch.tensor([maps.index(arm.config.maps[i % len(arm.config.maps)]) for i in ids.tolist()]))
    members, map_id = torch.cat(members), torch.cat(map_id)
    sim = WheeledSim(maps, num_robots=len(members), preset="p1", seed=cfg0.seed, noise=cfg0.noise, map_id=map_id,
                     device=cfg0.device)
    sim.state.robot_id.copy_(members.to(sim.state.robot_id))
    sim.reset()
    T.jitter_starts(sim, cfg0, cfg0.seed, members)
    robot, groups = sim.model.robot, []
    for group_arms in keyed.values():
        rows = slice(group_arms[0].rows.start, group_arms[-1].rows.stop)
        P = rows.stop - rows.start
        per = [per_learner_values(arm, robot) for arm in group_arms]
        per = {k: torch.cat([p[k] for p in per]).to(cfg0.device) for k in PER_LEARNER}
        cfg = group_arms[0].config
        hflc = p1_hflc(batch_shape=(P,), initial=cfg.initial).to(cfg0.device)
        learner = OnlineFCS(hflc, cfg.fcs, robot_width=robot.width, robot_length=robot.length, seed=cfg0.seed,
                            members=members[rows].to(cfg0.device), per_learner=per)
        first_solve = torch.cat([torch.full((a.rows.stop - a.rows.start,), a.config.stop == "first_solve")
                                 for a in group_arms])
        max_gen = torch.cat([torch.full((a.rows.stop - a.rows.start,), a.config.max_generations) for a in group_arms])
        groups.append(Group(group_arms, rows, learner, first_solve.to(cfg0.device), max_gen.to(cfg0.device)))
    return sim, groups


def observe(sim, beacon: torch.Tensor) -> Observation:
    """``trainers.online_fcs.observe`` with the goal bearing zeroed where ``beacon [P]`` is false."""
    obs = T.observe(sim, True)
    sensors = obs.sensors.clone()
    sensors[:, 7] = torch.where(beacon, sensors[:, 7], torch.zeros_like(sensors[:, 7]))
    return obs._replace(sensors=sensors)


def rows_of(obs: Observation, rows: slice) -> Observation:
    return Observation(*(x[rows] for x in obs))


def run(arms: list[Arm], steps: int) -> tuple[list[Group], object, int, float]:
    """Step every arm ``steps`` control steps (or until all learners are done), as
    ``trainers.online_fcs.train`` steps one run: react, teleport to SB, command, step, record."""
    sim, groups = build(arms)
    P = sim.model.num_robots
    dev = sim.state.pose.device
    beacon = torch.zeros(P, dtype=torch.bool, device=dev)
    for arm in arms:
        beacon[arm.rows] = arm.config.beacon
    cmd = torch.zeros(P, 2, device=dev)
    t0 = time.perf_counter()
    bar = tqdm(range(steps), desc=f"P1 arms ({len(arms)} arms, {P} learners, {len(groups)} learner groups)",
               unit="step", mininterval=30.0)
    t = -1
    for t in bar:
        obs = observe(sim, beacon)
        teleport = torch.zeros(P, dtype=torch.bool, device=dev)
        poses = torch.zeros(P, 3, device=dev)
        for g in groups:
            teleport[g.rows], poses[g.rows] = g.learner.react(rows_of(obs, g.rows))
        if bool(teleport.any()):
            sim.set_pose(poses[teleport], teleport)
            obs = observe(sim, beacon)
        for g in groups:
            cmd[g.rows] = g.learner.command(obs.sensors[g.rows])
        sim.step(cmd)
        done = True
        for g in groups:
            lr = g.learner
            lr.record(sim.state.wheel[g.rows])
            lr.phase = torch.where(g.first_solve & (lr.solved > 0), DONE, lr.phase)
            lr.phase = torch.where((g.max_generations > 0) & (lr.generations >= g.max_generations), DONE, lr.phase)
            done &= bool((lr.phase == DONE).all())
        if (t + 1) % 1000 == 0:
            bar.set_postfix_str(" ".join(f"{a.name}={int(escaped_of(groups, a).sum())}" for a in arms))
        if done:
            break
    bar.close()
    return groups, sim, t + 1, time.perf_counter() - t0


def group_of(groups: list[Group], arm: Arm) -> tuple[Group, slice]:
    """The arm's group and its rows inside the group's learner."""
    g = next(g for g in groups if arm in g.arms)
    return g, slice(arm.rows.start - g.rows.start, arm.rows.stop - g.rows.start)


def escaped_of(groups, arm) -> torch.Tensor:
    g, r = group_of(groups, arm)
    return g.learner.escape_step[r] >= 0


# ---------------------------------------------------------------------------------- results
def arm_results(groups: list[Group], arm: Arm, dt: float) -> dict:
    """Per-learner numbers of one arm and their summary (escapes as in ``trainers.online_fcs.summarize``:
    ``stop=escape`` counts an escape, ``first_solve`` a solved situation, a learner stopped by
    ``max_generations`` does not count)."""
    g, r = group_of(groups, arm)
    lr, cfg = g.learner, arm.config
    escaped = lr.escape_step[r] >= 0
    ok = escaped if cfg.stop == "escape" else lr.solved[r] > 0
    if cfg.max_generations:
        ok &= lr.generations[r] < cfg.max_generations
    gens = lr.generations[r].tolist()
    minutes = [float(s) * dt / 60 if bool(e) else None for s, e in zip(lr.escape_step[r], escaped)]
    changed = {n: v[r].tolist() for n, v in lr.rules_changed().items()}
    learners = [dict(learner=int(m), map=cfg.maps[int(m) % len(cfg.maps)], success=bool(ok[i]), generations=gens[i],
                     escape_minutes=minutes[i], situations=int(lr.situations[r][i]), ltm_hits=int(lr.ltm_hits[r][i]),
                     ltm_trials=int(lr.ltm_trials[r][i]), gave_up=int(lr.gave_up[r][i]),
                     **{f"rules_{n}": changed[n][i] for n in changed})
                for i, m in enumerate(cfg.members().tolist())]
    good = [x["generations"] for x in learners if x["success"]]
    esc_min = [x["escape_minutes"] for x in learners if x["success"] and x["escape_minutes"] is not None]
    per_map = {}
    for m in cfg.maps:
        mine = [x for x in learners if x["map"] == m]
        gm = [x["generations"] for x in mine if x["success"]]
        per_map[m] = dict(success=len(gm), of=len(mine), generations=describe(gm))
    return dict(name=arm.name, command=arm.command, config=arm.config_file, overrides=arm.overrides,
                success=len(good), of=len(learners), generations=describe(good), escape_minutes=describe(esc_min),
                situations=describe([x["situations"] for x in learners]),
                ltm_hits=describe([x["ltm_hits"] for x in learners]),
                gave_up=sum(x["gave_up"] for x in learners), per_map=per_map, learners=learners)


def describe(values: list[float]) -> dict:
    if not values:
        return dict(n=0, mean=None, sd=None, median=None)
    return dict(n=len(values), mean=statistics.mean(values), sd=statistics.stdev(values) if len(values) > 1 else 0.0,
                median=statistics.median(values))


def compare(arm: dict, ref: dict) -> dict:
    """Two-sided tests of ``arm`` against ``ref``: Fisher on the success share, Mann-Whitney U on
    generations (successful learners; all learners with the unsuccessful ranked last)."""
    from scipy.stats import fisher_exact, mannwhitneyu

    def gens(a, all_learners):
        worst = 1 + max(x["generations"] for r in (arm, ref) for x in r["learners"])
        return [x["generations"] if x["success"] else worst for x in a["learners"] if all_learners or x["success"]]

    out = dict(fisher_p=float(fisher_exact([[arm["success"], arm["of"] - arm["success"]],
                                            [ref["success"], ref["of"] - ref["success"]]])[1]))
    for key, all_learners in (("mw_p_escaped", False), ("mw_p_all", True)):
        a, b = gens(arm, all_learners), gens(ref, all_learners)
        out[key] = float(mannwhitneyu(a, b, alternative="two-sided").pvalue) if a and b else None
    return out


def _num(s: dict, key: str, digits: int = 1) -> str:
    return "-" if s[key] is None else f"{s[key]:.{digits}f}"


def _p(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def table(results: list[dict], reference: str) -> str:
    """The markdown table of the arms (one row each)."""
    lines = [f"| arm | escaped | generations (escaped) mean ± sd, median | sim. min to escape | situations / learner "
             f"| LTM hits / learner | gave up | Fisher p vs {reference} | MW p vs {reference} (escaped / all) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        g, c = r["generations"], r.get("vs_reference", {})
        gens = "-" if not g["n"] else f"{g['mean']:.1f} ± {g['sd']:.1f}, median {g['median']:g}"
        tests = ("—", "—") if r["name"] == reference else (_p(c["fisher_p"]), f"{_p(c['mw_p_escaped'])} / {_p(c['mw_p_all'])}")
        lines.append(f"| {r['name']} | {r['success']}/{r['of']} | {gens} | {_num(r['escape_minutes'], 'mean')} | "
                     f"{_num(r['situations'], 'mean')} | {_num(r['ltm_hits'], 'mean')} | {r['gave_up']} | {tests[0]} | {tests[1]} |")
    many = [r for r in results if len(r["per_map"]) > 1]
    for r in many:
        parts = [f"{Path(m).stem} {v['success']}/{v['of']} ({_num(v['generations'], 'mean')} ± "
                 f"{_num(v['generations'], 'sd')})" for m, v in r["per_map"].items()]
        lines.append(f"\n{r['name']} per map: " + ", ".join(parts))
    return "\n".join(lines) + "\n"


def write(out: Path, groups: list[Group], arms: list[Arm], results: list[dict], meta: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for arm, r in zip(arms, results):
        run = RunDir(out / arm.name)
        run.path.mkdir(parents=True, exist_ok=True)
        g, rows = group_of(groups, arm)
        lr = g.learner
        save_checkpoint(run.checkpoint_path(), {"learner": {"consequents": lr.consequents()[rows].clone(),
                                                            "escape_step": lr.escape_step[rows].clone(),
                                                            "solved": lr.solved[rows].clone()}})
        atomic_write_text(run.path / "results.json", json.dumps(r, indent=1))
        atomic_write_text(run.path / "results.md", f"# {arm.name}\n\n`{arm.command}`\n\n" + table([r], meta["reference"]))
    atomic_write_text(out / "results.json", json.dumps(dict(meta, arms=results), indent=1))
    header = [f"# P1 arms, {meta['steps']} steps, one batch of {meta['learners']} learners, wall {meta['wall_s']:.0f} s",
              "", *(f"- {r['name']}: `{r['command']}`" for r in results), ""]
    atomic_write_text(out / "results.md", "\n".join(header) + "\n" + table(results, meta["reference"]))


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="output folder")
    ap.add_argument("steps", type=int, help="control steps (0.1 s) for every arm")
    ap.add_argument("arms", nargs="+", help="NAME:CONFIG[:KEY=VALUE,...]")
    ap.add_argument("--reference", help="the arm the tests compare with (default: the first)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    arms = [parse_arm(a, args.steps) for a in args.arms]
    names = [a.name for a in arms]
    if len(set(names)) != len(names):
        raise SystemExit(f"arm names must differ: {names}")
    reference = args.reference or names[0]
    if reference not in names:
        raise SystemExit(f"--reference {reference!r} is not an arm ({', '.join(names)})")
    load0 = os.getloadavg()
    groups, sim, steps, wall = run(arms, args.steps)
    results = [arm_results(groups, arm, sim.model.dt) for arm in arms]
    ref = results[names.index(reference)]
    for r in results:
        if r is not ref:
            r["vs_reference"] = compare(r, ref)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M"), steps=steps, learners=sim.model.num_robots,
                learner_groups=len(groups), wall_s=wall, load_start=load0, load_end=os.getloadavg(),
                threads=args.threads, reference=reference)
    write(args.out, groups, arms, results, meta)
    print(table(results, reference))
    print(f"wall {wall:.0f} s, load {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}")
    return results


if __name__ == "__main__":
    main()
