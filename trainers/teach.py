"""P2's interactive teacher: ``fuzzyrl teach OUT`` -- a person picks the behaviour at every decision.

The field is drawn as text (:func:`draw_field`) with the feature state; one key per behaviour
(:data:`KEYS`). The lessons go to a JSON lesson file (format ``LESSON_FORMAT`` of
:mod:`.q_teaching`, the world's fingerprint inside) that ``lessons=FILE`` replays in training
(:func:`fuzzyrl.trainers.q_teaching.read_lessons` checks it).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import torch

from fuzzyrl.config import ConfigError
from fuzzyrl.runs import atomic_write_text

from .q_teaching import LESSON_FORMAT, NAMES, PLAYS, Config, _seed, make_env

__all__ = ["KEYS", "draw_field", "save_lessons", "teach_main"]

KEYS = {"f": 0, "c": 1, "a": 2, "k": 3, "d": 4}
"""one key per behaviour, in the env's action order (FB, CB, AG, KB, DB)"""


def draw_field(monitor: torch.Tensor, s: int, length: float = 4.0, width: float = 3.0, cols: int = 41, rows: int = 13) -> str:
    """The field as text: ``R`` with an arrow for the robot's heading, ``o`` the ball, ``[``/``]`` goals
    (target goal on the right); ``monitor`` is the env's ``[7]`` row (robot x, y, theta, ball x, y, ...)."""
    grid = [[" "] * cols for _ in range(rows)]
    cell = lambda x, y: (min(cols - 1, max(0, round((x / length + 0.5) * (cols - 1)))),  # noqa: E731
                         min(rows - 1, max(0, round((0.5 - y / width) * (rows - 1)))))
    for r in range(rows):
        grid[r][0] = grid[r][-1] = "|"
    for y in (-0.3, 0.0, 0.3):
        grid[cell(0, y)[1]][0], grid[cell(0, y)[1]][-1] = "[", "]"
    rx, ry, th, bx, by = (float(v) for v in monitor[:5])
    c, r = cell(bx, by)
    grid[r][c] = "o"
    c, r = cell(rx, ry)
    grid[r][c] = "R"
    arrow = ">/^\\<,v."[round((th % (2 * math.pi)) / (math.pi / 4)) % 8]
    c2, r2 = cell(rx + 0.1 * math.cos(th), ry + 0.1 * math.sin(th))
    if (c2, r2) != (c, r) and grid[r2][c2] == " ":
        grid[r2][c2] = arrow
    bits = f"{s:04b}"
    events = ", ".join(n for n, b in zip(("ball found", "ball near", "behind ball", "aligned"), bits) if b == "1") or "none"
    edge = "+" + "-" * (cols - 2) + "+"
    return "\n".join([edge, *("".join(g) for g in grid), edge, f"feature state {s} = {bits} ({events})"])


def save_lessons(path: Path, config: Config, lessons: list[dict]) -> None:
    """Write ``lessons`` with the world of ``config`` to the lesson file ``path`` (atomically)."""
    atomic_write_text(path, json.dumps({"format": LESSON_FORMAT, "version": 1, "world": config.fingerprint(),
                                        "lessons": lessons}, indent=1))


def teach_main(argv: list[str] | None = None, stdin=None, stdout=None) -> int:
    """``fuzzyrl teach OUT [--config CONFIG] [--plays play1,...] [key=value ...]``: teach at the terminal.

    Per decision the field is drawn as text with the feature state; type one key per behaviour
    (f FB, c CB, a AG, k KB, d DB; then Enter), q to save and stop. Each lesson (one per play)
    runs until a goal or the episode limit. The lessons are saved atomically to OUT after every
    lesson and on q / end of input, and ``lessons=OUT`` replays them in training. An unknown key
    is refused with a message and asked again. Returns 0 when every lesson ended, 1 if stopped
    early (the file then holds the decisions so far), 2 on bad arguments.
    """
    import argparse

    from fuzzyrl.config import load_config

    stdin, stdout = stdin or sys.stdin, stdout or sys.stdout
    ap = argparse.ArgumentParser(prog="fuzzyrl teach", description=teach_main.__doc__.split("\n\n")[0])
    ap.add_argument("out", help="lesson file to write (JSON)")
    ap.add_argument("--config", help="a p2 YAML preset whose world the lessons are for (default: the trainer's)")
    ap.add_argument("--plays", default=",".join(PLAYS), help="comma-separated plays, one lesson each")
    ap.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    ap.add_argument("overrides", nargs="*", help="key=value config overrides (seed=3, noise=false, ...)")
    try:
        args = ap.parse_intermixed_args(argv)
        config = load_config(Config, args.config, args.overrides)
    except (SystemExit, ConfigError) as err:
        if isinstance(err, ConfigError):
            print(f"fuzzyrl teach: {err}", file=stdout)
        return 2
    plays = [p.strip() for p in args.plays.split(",") if p.strip()]
    bad = [p for p in plays if p not in PLAYS]
    out = Path(args.out)
    if bad or not plays:
        print(f"fuzzyrl teach: unknown play(s) {bad} (plays: {', '.join(PLAYS)})", file=stdout)
        return 2
    if out.exists() and not args.force:
        print(f"fuzzyrl teach: {out} exists (use --force to overwrite)", file=stdout)
        return 2
    keys = "  ".join(f"{k}={NAMES[v]}" for k, v in KEYS.items())
    lessons: list[dict] = []
    env = make_env(config, [plays[0]])
    world = config.world()
    for j, play in enumerate(plays):
        env.start = play
        env.set_seed(_seed(config, 1000 + j))
        td = env.reset()
        lesson = {"play": play, "complete": False, "decisions": []}
        lessons.append(lesson)
        steps = 0
        print(f"\n=== lesson {j + 1}/{len(plays)}: {play} ===", file=stdout)
        while True:
            s = int(td["feature_state"][0])
            print(draw_field(td["monitor"][0], s, world.field.length, world.field.width), file=stdout)
            print(f"step {steps}/{config.max_steps}   keys: {keys}  q=save and quit", file=stdout)
            key = None
            while key is None:
                print("behaviour> ", end="", file=stdout, flush=True)
                line = stdin.readline()
                if not line:  # end of input: keep what was taught
                    save_lessons(out, config, lessons)
                    print(f"\ninput ended: saved {sum(len(x['decisions']) for x in lessons)} decisions to {out}", file=stdout)
                    return 1
                c = line.strip()[:1].lower()
                if c == "q":
                    save_lessons(out, config, lessons)
                    print(f"saved {sum(len(x['decisions']) for x in lessons)} decisions to {out}", file=stdout)
                    return 1
                if c in KEYS and len(line.strip()) == 1:
                    key = KEYS[c]
                else:
                    print(f"unknown key {line.strip()!r}: use one of {keys}, or q", file=stdout)
            td["action"] = torch.tensor([key])
            nxt = env.step(td)["next"]
            k = int(nxt["steps"][0])
            steps += k
            done = bool(nxt["done"][0])
            lesson["decisions"].append([s, key, float(nxt["reward"][0]), int(nxt["feature_state"][0]),
                                        int(bool(nxt["terminated"][0])), k])
            td = nxt
            if done:
                lesson["complete"] = True
                scored = bool(nxt["terminated"][0])
                print(f"lesson {j + 1} over: {'goal' if scored else 'time limit'} after {steps} steps", file=stdout)
                save_lessons(out, config, lessons)
                break
    print(f"saved {len(lessons)} lessons to {out}", file=stdout)
    return 0
