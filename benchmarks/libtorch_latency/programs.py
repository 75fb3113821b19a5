"""Export one TorchScript program per controller kind for the libtorch latency harness.

    python benchmarks/libtorch_latency/programs.py OUT_DIR

writes ``OUT_DIR/<name>.pt`` and ``OUT_DIR/manifest.json`` (name -> file, input width, aten ops in
the frozen graph, and the first output row in Python on the harness's input, to compare with the
C++ line), then ``latency`` runs each file (see ``run.sh``). The controllers:

* ``hflc``: P1's HFLC (8 inputs, 4 behaviours, weighted average) with learned consequents;
* ``wa`` / ``coa``: 2 inputs x 5 triangles, 25 rules, weighted average / singleton COA;
* ``centroid_1x3``: 1 input, 3 rules, exact Mamdani centroid (max-min) over 3 triangles;
* ``centroid_25``: 2 inputs x 5 sets (shoulders, triangles, a trapezoid), 25 rules, min t-norm,
  exact centroid over 2 outputs (5 and 3 sets: shoulders, triangles, trapezoids);
* ``centroid_grid``: ``centroid_25`` with ``centroid="grid"`` (1001 points);
* ``mlp``: an 8-32-32-2 tanh MLP (the floor of a non-fuzzy policy);
* ``hflc_actor``: the HFLC as a TensorDict actor (``fuzzy_actor``: sonar + beacon keys, scaling);
* ``hflc_pop4``: a population of 4 HFLCs (``batch_shape=(4,)``), input ``[4, 1, 8]``.

Run it with any fuzzyrl on the path (e.g. an older checkout's, for the "before" programs).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from fuzzyrl.algorithms.online_fcs import p1_hflc
from fuzzyrl.export import to_torchscript
from fuzzyrl.fuzzy import FuzzyController
from fuzzyrl.fuzzy.membership import Variable, left_shoulder, right_shoulder, trapezoid, triangle
from fuzzyrl.fuzzy.rules import parse_rules


def harness_input(width: int) -> torch.Tensor:
    """The C++ harness's input: ``torch::manual_seed(0); rand({1, I}) * 2``, last entry minus 1."""
    torch.manual_seed(0)
    x = torch.rand(1, width) * 2.0
    x[0, -1] -= 1.0
    return x


def controllers() -> dict[str, torch.nn.Module]:
    h = p1_hflc()
    g = torch.Generator().manual_seed(1)
    for n in h.behaviour_names[:3]:
        b = h.behaviours[n]
        b.consequents.copy_(torch.randint(0, 4, b.consequents.shape, generator=g))
    tri = [triangle(f"s{k}", (k - 1) / 4, k / 4, (k + 1) / 4) for k in range(5)]
    a, b = Variable("a", tri, (0, 1)), Variable("b", tri, (0, 1))
    u5 = Variable("u", [triangle(f"o{k}", (k - 1) / 4, k / 4, (k + 1) / 4) for k in range(5)], (0, 1))
    text = "\n".join(f"IF a IS s{i} AND b IS s{j} THEN u IS o{(i + j) % 5}" for i in range(5) for j in range(5))
    out = {"hflc": h}
    for d in ("weighted_average", "singleton_coa"):
        out["wa" if d == "weighted_average" else "coa"] = FuzzyController(
            [a, b], [u5], parse_rules(text, [a, b], [u5]), tnorm="product", defuzz=d, default=0.5)
    err = Variable("err", [triangle("neg", -2, -1, 0), triangle("zero", -1, 0, 1), triangle("pos", 0, 1, 2)], (-1, 1))
    u3 = Variable("u", [triangle("down", -2, -1, 0), triangle("hold", -1, 0, 1), triangle("up", 0, 1, 2)], (-1, 1))
    rules = parse_rules("IF err IS neg THEN u IS up\nIF err IS zero THEN u IS hold\nIF err IS pos THEN u IS down",
                        [err], [u3])
    out["centroid_1x3"] = FuzzyController([err], [u3], rules, tnorm="min", defuzz="centroid")
    mixed = [left_shoulder("vl", 0.1, 0.35), triangle("l", 0.1, 0.3, 0.5), trapezoid("m", 0.3, 0.45, 0.55, 0.7),
             triangle("h", 0.5, 0.7, 0.9), right_shoulder("vh", 0.65, 0.9)]
    p, q = Variable("p", mixed, (0, 2)), Variable("q", tri, (0, 2))
    v = Variable("v", [left_shoulder("n2", -0.8, -0.3), triangle("n1", -0.8, -0.4, 0.0),
                       trapezoid("z", -0.3, -0.1, 0.1, 0.3), triangle("p1", 0.0, 0.5, 0.8),
                       right_shoulder("p2", 0.4, 0.9)], (-1, 1))
    w = Variable("w", [trapezoid("slow", 0, 0, 0.2, 0.5), triangle("mid", 0.2, 0.5, 0.8),
                       trapezoid("fast", 0.5, 0.8, 1, 1)], (0, 1))
    names_p, names_v, names_w = [t.name for t in mixed], [t.name for t in v.terms], [t.name for t in w.terms]
    text = "\n".join(f"IF p IS {names_p[i]} AND q IS s{j} THEN v IS {names_v[(i + 2 * j) % 5]} AND w IS "
                     f"{names_w[(i * j) % 3]}" for i in range(5) for j in range(5))
    for method in ("exact", "grid"):
        out["centroid_25" if method == "exact" else "centroid_grid"] = FuzzyController(
            [p, q], [v, w], parse_rules(text, [p, q], [v, w]), tnorm="min", defuzz="centroid", centroid=method,
            default=[0.0, 0.5])
    from fuzzyrl.actors import fuzzy_actor

    out["hflc_actor"] = fuzzy_actor(h, {"sonar": list(range(7)), "beacon": [0]}, scale=[1.0] * 7 + [-1.0])
    out["hflc_pop4"] = p1_hflc(batch_shape=(4,))
    torch.manual_seed(3)
    out["mlp"] = torch.nn.Sequential(torch.nn.Linear(8, 32), torch.nn.Tanh(), torch.nn.Linear(32, 32),
                                     torch.nn.Tanh(), torch.nn.Linear(32, 2))
    return out


def main(out_dir: str) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    manifest = {}
    from tensordict import TensorDict

    for name, policy in controllers().items():
        width = policy.num_inputs if isinstance(policy, FuzzyController) else 8  # the HFLC and the MLP read 8
        lead = list(getattr(policy, "batch_shape", ()))
        path = out / f"{name}.pt"
        if name == "hflc_actor":  # the in_keys concatenated: 7 sonars, then the beacon (a [1] key here)
            example = TensorDict({"sonar": torch.rand(2, 7), "beacon": torch.rand(2, 1)}, batch_size=[2])
            prog = to_torchscript(policy, path, example=example)
            x = harness_input(width)
            with torch.no_grad():
                want = policy(TensorDict({"sonar": x[:, :7], "beacon": x[:, 7:]}, batch_size=[1]))["action"]
                got = prog(x)
        else:
            prog = to_torchscript(policy, path, example=torch.rand(*lead, 2, width))
            x = harness_input(width).expand(*lead, 1, width).contiguous()
            with torch.no_grad():
                want, got = policy(x), prog(x)
        ops = sum(1 for n in prog.graph.nodes() if n.kind().startswith("aten::"))
        manifest[name] = {"file": str(path), "inputs": width, "lead": lead, "aten_ops": ops,
                          "python_output": [round(float(t), 6) for t in got.reshape(-1)],
                          "max_abs_vs_eager": float((want - got).abs().max())}
        print(f"{name:14s} inputs {width}  aten ops {ops:4d}  output {manifest[name]['python_output']}")
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "build/libtorch_programs")
