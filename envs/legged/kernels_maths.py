"""Small maths and random numbers shared by the legged kernels (Warp functions only).

Angles, fast branch-free atan2 and sincos (polynomials: max errors 1.7e-6 and 1.3e-7 rad; libm's
were a sixth of the step's time), the ziggurat standard normal, and the noise stream ids: each
random draw is keyed on (seed, robot id, the robot's step tick, stream) through
:func:`fuzzyrl.envs.noise.noise_state`, so a robot's noise does not depend on the batch size or
the device. Warp user functions take scalars by value, so the RNG state is threaded through
return values.
"""

from __future__ import annotations

import warp as wp

from .kernels_structs import MODULE_OPTIONS, Params

wp.set_module_options(MODULE_OPTIONS)

__all__ = [
    "PI", "TWO_PI", "STREAM_MOTION", "STREAM_KICK", "STREAM_PERCEPTION", "STREAM_RESET", "STREAM_REFRESH",
    "wrap", "fast_atan2", "fast_sincos", "randn", "randf_", "to_robot",
]

PI = wp.constant(3.14159265358979)
TWO_PI = wp.constant(6.28318530717959)

# noise streams: the last part of the noise key, one per kind of draw (the values are part of
# the reproducibility contract: changing one changes every noisy result)
STREAM_MOTION = wp.constant(1)
STREAM_KICK = wp.constant(2)
STREAM_PERCEPTION = wp.constant(3)
STREAM_RESET = wp.constant(5)
STREAM_REFRESH = wp.constant(6)


@wp.func
def wrap(a: float):
    """Angle wrapped to [-pi, pi)."""
    return a - TWO_PI * wp.floor((a + PI) / TWO_PI)


@wp.func
def fast_atan2(y: float, x: float):
    """atan2 from an odd degree-11 polynomial on [0, 1]; max error 1.7e-6 rad.

    Branch-free (selects) with an Estrin-scheme polynomial: this runs for every object of every
    robot, and its latency, not its operation count, is what costs on a CPU."""
    ax = wp.abs(x)
    ay = wp.abs(y)
    swap = ay > ax
    mx = wp.where(swap, ay, ax)
    mn = wp.where(swap, ax, ay)
    a = mn / (mx + 1.0e-30)
    s = a * a
    s2 = s * s
    lo = (0.99997726 - 0.33262347 * s) + s2 * (0.19354346 - 0.11643287 * s)
    hi = 0.05265332 - 0.01172120 * s
    r = a * (lo + (s2 * s2) * hi)
    r = wp.where(swap, 1.57079633 - r, r)
    r = wp.where(x < 0.0, PI - r, r)
    return wp.where(y < 0.0, -r, r)


@wp.func
def fast_sincos(a: float):
    """(sin a, cos a): Cody-Waite reduction to [-pi/4, pi/4] and Cephes polynomials, branch-free;
    error <= 1.3e-7 for |a| <= 10 (libm sincosf was a sixth of the step's time)."""
    k = wp.floor(a * 0.636619772 + 0.5)
    r = (a - k * 1.5703125) - k * 4.83826795e-4
    z = r * r
    sr = r + r * z * (-1.6666654611e-1 + z * (8.3321608736e-3 + z * (-1.9515295891e-4)))
    cr = 1.0 - 0.5 * z + z * z * (4.166664568298827e-2 + z * (-1.388731625493765e-3 + z * 2.443315711809948e-5))
    q = int(k)
    odd = (q & 1) != 0
    # quadrant q: sin = +-(cr if q odd else sr), cos = +-(sr if q odd else cr); signs by
    # arithmetic, as nested selects compiled to unpredictable branches
    ss = float(1 - 2 * ((q >> 1) & 1))
    cs = float(1 - 2 * (((q + 1) >> 1) & 1))
    return ss * wp.where(odd, cr, sr), cs * wp.where(odd, sr, cr)


@wp.func
def randn(state: wp.uint32, p: Params):
    """One standard normal and the advanced RNG state: Marsaglia & Tsang's ziggurat (128 layers,
    tables in Params). About 97 % of draws take the fast path (one random int, a table lookup, a
    multiply); it replaced Box-Muller, whose log and sincos were a quarter of a noisy step."""
    hz = wp.randi(state)
    iz = hz & 127
    x = float(hz) * p.zig_w[iz]
    if wp.abs(hz) >= p.zig_k[iz]:
        done = bool(False)  # noqa: UP018 (a Warp dynamic variable)
        for _t in range(32):
            if not done:
                if iz == 0:
                    # the tail beyond r = 3.442620 (Marsaglia's exponential rejection)
                    for _u in range(32):
                        if not done:
                            xx = -wp.log(wp.max(wp.randf(state), 1.0e-12)) * 0.2904764
                            yy = -wp.log(wp.max(wp.randf(state), 1.0e-12))
                            if yy + yy >= xx * xx:
                                x = wp.where(hz > 0, 3.442620 + xx, -3.442620 - xx)
                                done = True
                    done = True
                else:
                    u = wp.randf(state)
                    if p.zig_f[iz] + u * (p.zig_f[iz - 1] - p.zig_f[iz]) < wp.exp(-0.5 * x * x):
                        done = True
                    else:
                        hz = wp.randi(state)
                        iz = hz & 127
                        x = float(hz) * p.zig_w[iz]
                        if wp.abs(hz) < p.zig_k[iz]:
                            done = True
    return x, state


@wp.func
def randf_(state: wp.uint32):
    """A uniform [0, 1) number and the advanced RNG state."""
    u = wp.randf(state)
    return u, state


@wp.func
def to_robot(rel: wp.vec2, c: float, s: float):
    """World-frame offset -> robot frame (heading with cos c, sin s)."""
    return wp.vec2(c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1])
