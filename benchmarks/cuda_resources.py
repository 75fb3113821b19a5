"""Registers, local memory and code size of the CUDA builds (simulators, fuzzy kernel), no GPU.

Warp's bundled NVRTC compiles a module for a CUDA architecture on any machine
(``wp.compile_aot_module``); the cubin it writes records, per kernel, the registers a thread
holds and its stack frame (local memory: spills and arrays indexed at run time), and its code
size. From those and the block size this prints the theoretical occupancy on an H100 / H200
(sm_90: 65 536 registers and 64 warps per multiprocessor, registers given out per warp in
steps of 256). It is the first thing to read before changing a kernel (the device time to
profile on a card is scarce) and what ``ncu`` would report as "registers per thread" and
"theoretical occupancy"; speed itself needs the card (``benchmarks/run_gpu.sh``).

    python benchmarks/cuda_resources.py                       # every build below, sm_90
    python benchmarks/cuda_resources.py --only fuzzy          # the fuzzy inference kernel's builds
    python benchmarks/cuda_resources.py --only soccer --json
"""

from __future__ import annotations

import argparse
import json
import struct
import tempfile
from pathlib import Path

REGS_PER_SM = 65536
WARPS_PER_SM = 64
BLOCKS_PER_SM = 32
_REGCOUNT, _FRAME_SIZE = 0x2F, 0x11  # EIATTR codes in a cubin's .nv.info section


def cubin_resources(path: str | Path) -> dict[str, dict[str, int]]:
    """Per kernel symbol in a cubin (ELF): ``{"regs", "frame_bytes", "code_bytes"}``."""
    b = Path(path).read_bytes()
    if b[:4] != b"\x7fELF" or b[4] != 2:
        raise ValueError(f"{path}: not a 64-bit ELF cubin")
    (shoff,) = struct.unpack_from("<Q", b, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", b, 0x3A)
    secs = [struct.unpack_from("<IIQQQQIIQQ", b, shoff + k * shentsize) for k in range(shnum)]

    def cstr(off: int) -> str:
        return b[off : b.index(b"\0", off)].decode()

    names = [cstr(secs[shstrndx][4] + s[0]) for s in secs]
    out: dict[str, dict[str, int]] = {}
    symbols: dict[int, str] = {}
    for s in secs:
        if s[1] == 2:  # SHT_SYMTAB: 24-byte entries, names in the linked string table
            strtab = secs[s[6]][4]
            for k in range(s[5] // 24):
                symbols[k] = cstr(strtab + struct.unpack_from("<I", b, s[4] + k * 24)[0])
    for s, name in zip(secs, names):
        if name.startswith(".text."):
            out[name[6:]] = {"regs": 0, "frame_bytes": 0, "code_bytes": s[5]}
    for s, name in zip(secs, names):
        if name != ".nv.info":
            continue
        d, i = b[s[4] : s[4] + s[5]], 0
        while i + 1 < len(d):
            fmt, attr = d[i], d[i + 1]
            i += 2
            if fmt == 4:  # a sized value: (symbol, value) for the attributes read here
                (size,) = struct.unpack_from("<H", d, i)
                payload, i = d[i + 2 : i + 2 + size], i + 2 + size
                if attr in (_REGCOUNT, _FRAME_SIZE) and size >= 8:
                    sym, value = struct.unpack_from("<II", payload)
                    kernel = out.get(symbols.get(sym, ""))
                    if kernel is not None:
                        kernel["regs" if attr == _REGCOUNT else "frame_bytes"] = value
            elif fmt == 3:
                i += 2
            elif fmt == 2:
                i += 1
    return out


def occupancy(regs: int, block: int) -> float:
    """Theoretical occupancy (active warps / 64) of a kernel on sm_90, limited by registers."""
    warps = -(-block // 32)
    per_warp = -(-max(regs, 1) * 32 // 256) * 256
    blocks = min(BLOCKS_PER_SM, REGS_PER_SM // (per_warp * warps), WARPS_PER_SM // warps)
    return blocks * warps / WARPS_PER_SM


def compile_kernel(kernel, arch: int, workdir: Path) -> dict:
    """Compile ``kernel``'s Warp module for ``arch`` and read its forward kernel's resources."""
    import warp as wp

    paths = wp.compile_aot_module(kernel.module, arch=arch, module_dir=workdir / kernel.module.name, use_ptx=False)
    block = kernel.module.options.get("block_dim", 256)
    for p in paths:
        for sym, res in cubin_resources(p).items():
            if sym.startswith(kernel.key) and sym.endswith("_cuda_kernel_forward"):
                return {**res, "block": block, "occupancy": occupancy(res["regs"], block)}
    raise RuntimeError(f"{kernel.key}: no forward kernel in {paths}")


def soccer_builds(builds):
    from fuzzyrl.envs.legged import kernels as lk

    for build in builds:
        for kernel, per in lk.cuda_step_kernels(build):
            yield "soccer", build, f"{kernel.key.split('_locals__')[-1]} (a thread per {per[:-1]})", kernel


def wheeled_builds(preset: str, builds):
    from fuzzyrl.envs.wheeled import WheeledSim
    from fuzzyrl.envs.wheeled import kernels as wk
    from fuzzyrl.envs.wheeled import kernels_rays as wr

    m = WheeledSim("p4_room" if preset == "p4" else "p1_complex", 4, preset=preset).model
    for build in builds:
        name, block, blocks = wk.parse_variant(build)
        table = None
        if name.startswith("baked"):
            S = m.num_sensors
            table = wk.bake_table(m.rays, m.ray_sensor, m.ray_range, m.sensor_par[:S, 0])
        yield f"wheeled {preset}", build, "step (a thread per robot)", wk.step_kernel(m.robot.footprint, m.clusters, build, table)
        if name.startswith("split"):
            yield f"wheeled {preset}", build, "readings (a thread per robot and 4 rays)", wr.rays_kernel(name == "split_rcp", block, blocks)
            yield f"wheeled {preset}", build, "range noise (a thread per robot; the CPU's)", wr.noise_kernel
            yield f"wheeled {preset}", build, "range noise, tiled (a block of robots in shared memory; CUDA's)", wr.noise_tiled_kernel()


def fuzzy_builds(builds):
    import sys

    from fuzzyrl.fuzzy.kernel import ControllerKernel

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the benchmark controllers
    from fuzzy_cases import reference_controller

    for name, variant in (("height", "ts0_prod"), ("coa", "singleton_coa"), ("centroid", "mamdani_centroid")):
        for build in builds:
            kernel = ControllerKernel(reference_controller(variant), device="cpu", backend="warp", build=build)
            yield "fuzzy", build, f"{name} (a thread per sample)", kernel._kernel


BUILDS = {
    "fuzzy": lambda: fuzzy_builds(["generic", "static", "baked"]),
    "soccer": lambda: soccer_builds(["plain", "plain/128x4", "split", "split/128x4"]),
    "p1": lambda: wheeled_builds("p1", ["plain", "baked_rcp/128x4", "split_rcp/128x4"]),
    "p4": lambda: wheeled_builds("p4", ["rcp/128x4", "rays4_rcp/64x8", "split_rcp", "split_rcp/128x8"]),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", type=int, default=90, help="CUDA architecture (90: H100, H200)")
    ap.add_argument("--only", choices=sorted(BUILDS), action="append", help="a group of builds (repeatable)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    import warp as wp

    from fuzzyrl.warp_util import init

    init()  # quietly
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for group in args.only or list(BUILDS):
            for sim, build, part, kernel in BUILDS[group]():
                rows.append({"sim": sim, "build": build, "kernel": part, **compile_kernel(kernel, args.arch, Path(tmp))})
                if not args.json:
                    r = rows[-1]
                    print(
                        f"| {sim} | {build} | {part} | {r['regs']} | {r['frame_bytes']} | {r['code_bytes'] / 1024:.0f} kB "
                        f"| {r['block']} | {100 * r['occupancy']:.0f} % |",
                        flush=True,
                    )
    if args.json:
        print(json.dumps({"arch": args.arch, "warp": wp.__version__, "rows": rows}))


if __name__ == "__main__":
    main()
