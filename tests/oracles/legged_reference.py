"""Reference implementations of the primitive step with perception, for parity tests and the
benchmark (``benchmarks/soccer_step.py``): the same rules as the Warp kernel, written

* :class:`TorchSoccer` — as plain vectorised torch over [N] robots (what one would write
  without Warp), and
* :class:`NumpySoccer` — robot by robot in Python/NumPy (what a Gymnasium-style env does).

Both support one robot per field and the default command delay of one step; noise comes from
torch's / NumPy's generators (not keyed), so they match the Warp simulator exactly only with
noise off. They start from a :class:`~fuzzyrl.envs.legged.sim.SoccerSim`'s state
(:meth:`from_sim`) and write back comparable tensors (:meth:`state_dict`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from fuzzyrl.envs.legged.config import SoccerConfig
from fuzzyrl.envs.legged.ids import Command, HeadMode
from fuzzyrl.envs.legged.model import SoccerModel

__all__ = ["TorchSoccer", "NumpySoccer"]

STAND, KICK = int(Command.STAND), int(Command.KICK)
HEAD_AUTO, HEAD_SCAN, HEAD_FORWARD, HEAD_GOAL = (int(m) for m in (HeadMode.AUTO, HeadMode.SCAN, HeadMode.FORWARD, HeadMode.GOAL))
KEYS = ("pose", "ball_pos", "ball_vel", "cmd_buf", "pan", "scan_dir", "rec", "lmap", "feature", "monitor", "reward", "goal", "prev_dist", "prev_angle", "t")


def _wrap(a):
    return a - 2 * math.pi * torch.floor((a + math.pi) / (2 * math.pi))


class TorchSoccer:
    """Vectorised torch version of one primitive step (+ perception) for N fields, R = 1."""

    def __init__(self, config: SoccerConfig, num_fields: int, device="cpu", noisy: bool | None = None):
        if config.robots_per_field != 1 or config.robot.delay != 1:
            raise ValueError("TorchSoccer supports robots_per_field = 1 and delay = 1 only")
        self.cfg = config
        self.N = num_fields
        self.dev = torch.device(device)
        m = SoccerModel(config, "cpu")
        d = self.dev
        self.table = m.step_table.to(d)
        self.odo_table = m.odo_table.to(d)
        self.seg = m.segments.to(d)  # [12, 7]
        self.posts = m.posts.to(d)  # [4, 3]
        self.landmarks = m.landmarks.to(d)
        f, b = config.field, config.ball
        self.hl, self.hw, self.ghw = f.length / 2, f.width / 2, f.goal_width / 2
        self.post_r = f.post_radius
        self.noisy = config.noise if noisy is None else noisy
        self.focal = m.focal
        self.kpx = torch.tensor(
            [math.pi * (m.focal * b.radius) ** 2] + [m.focal**2 * f.goal_width * f.goal_height] * 2
            + [m.focal**2 * 2 * f.landmark_radius * f.landmark_height] * 6,
            device=d,
        )
        self.is_goal = torch.tensor([False, True, True] + [False] * 6, device=d)
        self.cv_decay = m.cv_decay
        z = lambda *s: torch.zeros(s, device=d)  # noqa: E731
        N = num_fields
        self.pose, self.ball_pos, self.ball_vel = z(N, 3), z(N, 2), z(N, 2)
        self.cmd_buf = torch.full((N,), STAND, dtype=torch.long, device=d)
        self.head = torch.zeros(N, dtype=torch.long, device=d)
        self.pan, self.scan_dir = z(N), torch.ones(N, device=d)
        self.rec, self.lmap = z(N, 9, 4), z(N, 9, 4)
        self.feature = torch.zeros(N, dtype=torch.long, device=d)
        self.monitor, self.reward = z(N, 7), z(N)
        self.goal = torch.zeros(N, dtype=torch.long, device=d)
        self.prev_dist, self.prev_angle = z(N), z(N)
        self.t = torch.zeros(N, dtype=torch.long, device=d)
        self.attack = torch.ones(N, device=d)

    @classmethod
    def from_sim(cls, sim) -> TorchSoccer:
        """A copy of a Warp sim's state (R = 1)."""
        ref = cls(sim.config, sim.num_fields, sim.device, noisy=sim.noise)
        st = sim.state
        ref.pose = st.pose.clone()
        ref.ball_pos, ref.ball_vel = st.ball_pos.clone(), st.ball_vel.clone()
        ref.cmd_buf = st.cmd_buf[:, 0].long().clone()
        ref.head = st.head_cmd.long().clone()
        ref.pan, ref.scan_dir = st.pan.clone(), st.scan_dir.clone()
        ref.rec, ref.lmap = st.rec.clone(), st.lmap.clone()
        ref.feature = st.feature.long().clone()
        ref.monitor, ref.reward = st.monitor.clone(), st.reward.clone()
        ref.goal = st.goal.long().clone()
        ref.prev_dist, ref.prev_angle = st.prev_dist.clone(), st.prev_angle.clone()
        ref.t = st.t.long().clone()
        ref.attack = st.attack.float().clone()
        return ref

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {
            "pose": self.pose, "ball_pos": self.ball_pos, "ball_vel": self.ball_vel, "cmd_buf": self.cmd_buf.unsqueeze(-1),
            "pan": self.pan, "scan_dir": self.scan_dir, "rec": self.rec, "lmap": self.lmap, "feature": self.feature,
            "monitor": self.monitor, "reward": self.reward, "goal": self.goal, "prev_dist": self.prev_dist,
            "prev_angle": self.prev_angle, "t": self.t,
        }

    # ------------------------------------------------------------------ geometry
    def push_out(self, q: torch.Tensor, radius: float) -> torch.Tensor:
        """[N, 2] discs out of walls and posts (the kernel's push_out, vectorised); only the
        rows near a wall are worked on."""
        x, y = q[:, 0], q[:, 1]
        fast = (x.abs() <= self.hl - radius - self.post_r) & (y.abs() <= self.hw - radius)
        if bool(fast.all()):
            return q
        idx = (~fast).nonzero().squeeze(-1)
        out = q.clone()
        out[idx] = self._push_out_rows(q[idx], radius)
        return out

    def _push_out_rows(self, q: torch.Tensor, radius: float) -> torch.Tensor:
        x, y = q[:, 0], q[:, 1]
        q2 = torch.stack([x, y.clamp(radius - self.hw, self.hw - radius)], -1)
        near = q2[:, 0].abs() > self.hl - radius - self.post_r
        pos_end = q2[:, 0] > 0
        for _ in range(2):
            for j in range(5):
                sg = self.seg[torch.where(pos_end, 2 + j, 7 + j)]  # [N, 7]
                a, tv, n, L = sg[:, 0:2], sg[:, 2:4], sg[:, 4:6], sg[:, 6]
                lam = ((q2 - a) * tv).sum(-1)
                sd = ((q2 - a) * n).sum(-1)
                hit = near & (lam >= 0) & (lam <= L) & (sd < radius) & (sd > -radius)
                q2 = q2 + n * torch.where(hit, radius - sd, torch.zeros_like(sd)).unsqueeze(-1)
            for j in range(2):
                c3 = self.posts[torch.where(pos_end, j, 2 + j)]
                c = c3[:, 0:2]
                m = q2 - c
                rr = c3[:, 2] + radius
                d2 = (m * m).sum(-1)
                d = d2.sqrt()
                hit = near & (d2 < rr * rr) & (d > 1e-9)
                q2 = torch.where(hit.unsqueeze(-1), c + m * (rr / d.clamp_min(1e-12)).unsqueeze(-1), q2)
        return q2

    @staticmethod
    def circle_hit(q, disp, c, rr):
        """[N, K] times at which q + t disp reaches distance rr of centres c [N or 1, K, 2] (2: none)."""
        m = q[:, None, :] - c
        b = (m * disp[:, None, :]).sum(-1)
        cc = (m * m).sum(-1) - rr * rr
        aa = (disp * disp).sum(-1, keepdim=True).clamp_min(1e-30)
        disc = b * b - aa * cc
        tc = torch.where(cc <= 0, torch.zeros_like(b), torch.where(disc >= 0, (-b - disc.clamp_min(0).sqrt()) / aa, torch.full_like(b, 2.0)))
        return torch.where(b < 0, tc, torch.full_like(tc, 2.0))

    def first_hit(self, q: torch.Tensor, disp: torch.Tensor, r: float, robot: torch.Tensor):
        """Earliest contact along q -> q + disp with the robot [N, 2], walls and posts: t [N]
        (2: none), normal [N, 2], restitution [N]."""
        seg = self.seg
        a, tv, n, L, es = seg[:, 0:2], seg[:, 2:4], seg[:, 4:6], seg[:, 6], seg[:, 7]
        dn = disp @ n.T  # [N, S]
        rel = q[:, None, :] - a[None]  # [N, S, 2]
        sd = (rel * n[None]).sum(-1)
        t = torch.where(sd > r, (sd - r) / (-dn).clamp_min(1e-30), torch.zeros_like(sd))
        lam = ((rel + disp[:, None, :] * t[..., None]) * tv[None]).sum(-1)
        ok = (dn < 0) & (sd > -r) & (lam >= 0) & (lam <= L)
        ts = torch.where(ok, t, torch.full_like(t, 2.0))
        c = self.posts[:, 0:2]
        tc = self.circle_hit(q, disp, c[None], self.posts[:, 2] + r)
        tr = self.circle_hit(q, disp, robot[:, None, :], self.cfg.robot.radius + r)  # [N, 1]
        tall = torch.cat([tr, ts, tc], 1)  # the kernel tests the robot first, then walls, posts
        best, k = tall.min(1)
        S = seg.shape[0]
        nseg = n[(k - 1).clamp(0, S - 1)]
        centre = torch.where((k == 0).unsqueeze(-1), robot, c[(k - 1 - S).clamp(0, c.shape[0] - 1)])
        hitp = q + disp * best.unsqueeze(-1) - centre
        ncirc = hitp / hitp.norm(dim=-1, keepdim=True).clamp_min(1e-9)
        is_seg = (k >= 1) & (k <= S)
        normal = torch.where(is_seg.unsqueeze(-1), nseg, ncirc)
        e_circ = torch.where(k == 0, self.cfg.ball.robot_restitution, self.cfg.ball.restitution)
        rest = torch.where(is_seg, es[(k - 1).clamp(0, S - 1)], e_circ)
        return best, normal, rest

    def ball_substep(self, p: torch.Tensor, v: torch.Tensor, h: float, robot: torch.Tensor):
        cb = self.cfg.ball
        fr, r = cb.friction, cb.radius
        speed = v.norm(dim=-1)
        moving = speed > 0
        dirv = v / speed.clamp_min(1e-30).unsqueeze(-1)
        dist = speed * h - 0.5 * fr * h * h
        ns = speed - fr * h
        stop = ns <= 0
        dist = torch.where(stop, speed * speed / (2 * max(fr, 1e-30)), dist)
        ns = torch.where(stop, torch.zeros_like(ns), ns)
        end = p + dirv * dist.unsqueeze(-1)
        lx, ly = self.hl - r - self.post_r, self.hw - r
        safe = (p[:, 0].abs() <= lx) & (p[:, 1].abs() <= ly) & (end[:, 0].abs() <= lx) & (end[:, 1].abs() <= ly)
        safe = safe & (self.circle_hit(p, end - p, robot[:, None, :], self.cfg.robot.radius + r)[:, 0] > 1)
        q, rem, scale, d = p.clone(), dist.clone(), torch.ones_like(dist), dirv.clone()
        slow = moving & ~safe
        if bool(slow.any()):
            idx = slow.nonzero().squeeze(-1)  # swept collisions only for balls near a wall or robot
            qs, rs, ss, ds = self._bounce_rows(q[idx], rem[idx], d[idx], r, robot[idx])
            q[idx], rem[idx], scale[idx], d[idx] = qs, rs, ss, ds
        newp = torch.where(safe.unsqueeze(-1), end, q)
        newv = torch.where(safe.unsqueeze(-1), dirv * ns.unsqueeze(-1), d * (ns * scale).unsqueeze(-1))
        return torch.where(moving.unsqueeze(-1), newp, p), torch.where(moving.unsqueeze(-1), newv, v)

    def _bounce_rows(self, q, rem, d, r, robot):
        scale = torch.ones_like(rem)
        for _ in range(4):
            active = rem > 0
            disp = d * rem.unsqueeze(-1)
            t, n, e = self.first_hit(q, disp, r, robot)
            nohit = active & (t > 1)
            hit = active & (t <= 1)
            q = torch.where(nohit.unsqueeze(-1), q + disp, q)
            rem = torch.where(nohit, torch.zeros_like(rem), rem)
            q = torch.where(hit.unsqueeze(-1), q + disp * t.clamp_max(1).unsqueeze(-1), q)
            dn = (d * n).sum(-1, keepdim=True)
            nd = d - (1 + e).unsqueeze(-1) * dn * n
            k = nd.norm(dim=-1)
            small = hit & (k < 1e-6)
            ok = hit & ~small
            rem = torch.where(small, torch.zeros_like(rem), rem)
            scale = torch.where(small, torch.zeros_like(scale), scale)
            d = torch.where(ok.unsqueeze(-1), nd / k.clamp_min(1e-30).unsqueeze(-1), d)
            rem = torch.where(ok, rem * (1 - t) * k, rem)
            scale = torch.where(ok, scale * k, scale)
        return q, rem, scale, d

    # ------------------------------------------------------------------ step
    def step(self, cmd: torch.Tensor, head: torch.Tensor | None = None) -> None:
        """One primitive step: walk (delayed command), kick/push, ball, goal, perception."""
        cfg, r = self.cfg, self.cfg.robot
        N = self.N
        if head is not None:
            self.head = head.long()
        else:
            self.head = torch.zeros(N, dtype=torch.long, device=self.dev)
        ex = self.cmd_buf
        self.cmd_buf = cmd.long().clamp(0, self.table.shape[0] - 1)
        step = self.table[ex]
        odo = self.odo_table[ex]
        q = self.pose
        dd = step
        if self.noisy:
            moving = (step * step).sum(-1, keepdim=True) > 0
            sig = torch.tensor(r.motion_noise_rel, device=self.dev) * step.abs() + torch.tensor(r.motion_noise_abs, device=self.dev)
            dd = torch.where(moving, step + torch.randn_like(step) * sig, step)
        mid = q[:, 2] + 0.5 * dd[:, 2]
        cm, sm = torch.cos(mid), torch.sin(mid)
        xy = torch.stack([q[:, 0] + dd[:, 0] * cm - dd[:, 1] * sm, q[:, 1] + dd[:, 0] * sm + dd[:, 1] * cm], -1)
        xy = self.push_out(xy, r.radius)
        rvel = (xy - q[:, :2]) / r.step_time
        pose = torch.cat([xy, _wrap(q[:, 2:3] + dd[:, 2:3])], -1)
        # kicks and pushes
        bp, bv = self.ball_pos, self.ball_vel
        contact = r.radius + cfg.ball.radius
        c, s = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
        rel = bp - pose[:, :2]
        u = c * rel[:, 0] + s * rel[:, 1]
        v = -s * rel[:, 0] + c * rel[:, 1]
        kick = (ex == KICK) & (torch.hypot(u, v) <= contact + r.kick_reach) & (torch.atan2(v, u).abs() <= r.kick_half_angle)
        speed = torch.full((N,), r.kick_speed, device=self.dev)
        ang = pose[:, 2]
        if self.noisy:
            speed = (speed * (1 + r.kick_speed_noise * torch.randn(N, device=self.dev))).clamp_min(0)
            ang = ang + r.kick_dir_noise * torch.randn(N, device=self.dev)
        bv = torch.where(kick.unsqueeze(-1), torch.stack([speed * torch.cos(ang), speed * torch.sin(ang)], -1), bv)
        delta = bp - pose[:, :2]
        dist = delta.norm(dim=-1)
        touch = dist < contact
        if bool(touch.any()):
            n = torch.where((dist > 1e-9).unsqueeze(-1), delta / dist.clamp_min(1e-30).unsqueeze(-1), torch.stack([c, s], -1))
            bp2 = pose[:, :2] + n * contact
            vn = (rvel * n).sum(-1) * r.push_gain
            bvn = (bv * n).sum(-1)
            bv2 = torch.where((vn > bvn).unsqueeze(-1), bv + (vn - bvn).unsqueeze(-1) * n, bv)
            bq = self.push_out(bp2, cfg.ball.radius)
            pinned = ((bq - bp2) ** 2).sum(-1) > 0
            m = bq - pose[:, :2]
            dm = m.norm(dim=-1)
            back = pinned & (dm < contact) & (dm > 1e-9)
            rp2 = self.push_out(bq - m * (contact / dm.clamp_min(1e-30)).unsqueeze(-1), r.radius)
            pose = torch.where((touch & back).unsqueeze(-1), torch.cat([rp2, pose[:, 2:3]], -1), pose)
            bp = torch.where(touch.unsqueeze(-1), torch.where(pinned.unsqueeze(-1), bq, bp2), bp)
            bv = torch.where(touch.unsqueeze(-1), bv2, bv)
        h = r.step_time / cfg.ball.substeps
        for _ in range(cfg.ball.substeps):
            bp, bv = self.ball_substep(bp, bv, h, pose[:, :2])
        self.pose, self.ball_pos, self.ball_vel = pose, bp, bv
        # goals
        br = cfg.ball.radius
        inmouth = bp[:, 1].abs() < self.ghw
        scored = torch.where(inmouth & (bp[:, 0] > self.hl + br), 1, torch.where(inmouth & (bp[:, 0] < -(self.hl + br)), -1, 0))
        scored = torch.where(self.goal == 0, scored, torch.zeros_like(scored))
        self.goal = torch.where(self.goal == 0, scored, self.goal)
        if not cfg.perception.odometry:
            odo = torch.tensor([0.0, 0.0, 1.0, 0.0], device=self.dev).expand(N, 4)
        self.perceive(odo, scored)
        self.t = self.t + 1

    def perceive(self, odo: torch.Tensor, scored: torch.Tensor) -> None:
        per, fe, rw = self.cfg.perception, self.cfg.features, self.cfg.rewards
        N = self.N
        rec = self.rec
        ux = rec[..., 0] - odo[:, None, 0]
        uy = rec[..., 1] - odo[:, None, 1]
        ch, sh = odo[:, None, 2], odo[:, None, 3]
        cv = rec[..., 3] * self.cv_decay
        cv = torch.where(cv < per.forget_cv, torch.zeros_like(cv), cv)
        rec = torch.stack([ch * ux + sh * uy, -sh * ux + ch * uy, rec[..., 2], cv], -1)
        # head
        mode = self.head
        tr = rec[torch.arange(N, device=self.dev), torch.where(mode == HEAD_GOAL, 1, 0)]
        track = (((mode == HEAD_AUTO) | (mode == HEAD_GOAL)) & (tr[:, 3] >= per.track_cv)) | (mode == HEAD_FORWARD)
        target = torch.where(mode == HEAD_FORWARD, torch.zeros_like(self.pan), torch.atan2(tr[:, 1], tr[:, 0]).clamp(-per.pan_limit, per.pan_limit))
        pan_t = self.pan + (target - self.pan).clamp(-per.pan_speed, per.pan_speed)
        pan_s = self.pan + self.scan_dir * per.pan_speed
        up, dn = pan_s >= per.pan_limit, pan_s <= -per.pan_limit
        sd = torch.where(up, -torch.ones_like(pan_s), torch.where(dn, torch.ones_like(pan_s), self.scan_dir))
        pan_s = pan_s.clamp(-per.pan_limit, per.pan_limit)
        self.pan = torch.where(track, pan_t, pan_s)
        self.scan_dir = torch.where(track, self.scan_dir, sd)
        # detection
        q = self.pose
        world = torch.cat([self.ball_pos[:, None], torch.stack([self.attack * self.hl, torch.zeros_like(self.attack)], -1)[:, None],
                           torch.stack([-self.attack * self.hl, torch.zeros_like(self.attack)], -1)[:, None],
                           self.landmarks[None].expand(N, 6, 2)], 1)
        rel = world - q[:, None, :2]
        c, s = torch.cos(q[:, 2:3]), torch.sin(q[:, 2:3])
        u = c * rel[..., 0] + s * rel[..., 1]
        v = -s * rel[..., 0] + c * rel[..., 1]
        cp, sp = torch.cos(self.pan)[:, None], torch.sin(self.pan)[:, None]
        uc = cp * u + sp * v
        vc = -sp * u + cp * v
        d2 = u * u + v * v + 1e-12
        d = d2.sqrt()
        big = torch.where(self.is_goal, self.kpx * rel[..., 0].abs() - per.min_pixels * d2 * d, self.kpx - per.min_pixels * d2)
        margin = torch.minimum(torch.minimum(uc, math.tan(per.fov / 2) * uc - vc.abs()), big)
        vis = margin > 0
        px = torch.where(self.is_goal, self.kpx * rel[..., 0].abs() / (d2 * d), self.kpx / d2).clamp_max(per.image_width * per.image_height)
        ru, rv, pm = u, v, px
        if self.noisy:
            nb, nd, ns = torch.randn(3, N, 9, device=self.dev)
            k = torch.maximum(1 + per.distance_noise * nd, 1e-3 / d)
            cb, sb = torch.cos(per.bearing_noise * nb), torch.sin(per.bearing_noise * nb)
            ru, rv = k * (u * cb - v * sb), k * (v * cb + u * sb)
            pm = (pm * (1 + per.size_noise * ns)).clamp_min(0)
        meas = torch.stack([ru, rv, pm, torch.ones_like(pm)], -1)
        rec = torch.where(vis.unsqueeze(-1), meas, rec)
        self.rec = rec
        known = (rec[..., 3] > 0).float().unsqueeze(-1)
        self.lmap = torch.stack([torch.atan2(rec[..., 1], rec[..., 0]), torch.hypot(rec[..., 0], rec[..., 1]), rec[..., 2], rec[..., 3]], -1) * known
        # features, monitor, reward
        b, g = self.lmap[:, 0], self.lmap[:, 1]
        p1 = b[:, 3] >= fe.found_cv
        p2 = p1 & (b[:, 1] <= fe.near_distance) & (b[:, 0].abs() <= fe.near_angle)
        diff = _wrap(g[:, 0] - b[:, 0]).abs()
        p3 = p1 & (g[:, 3] >= fe.goal_cv) & (b[:, 1] <= fe.behind_distance) & (diff <= fe.behind_angle)
        p4 = p3 & (b[:, 1] <= fe.aligned_distance) & (diff <= fe.aligned_angle) & (b[:, 0].abs() <= fe.aligned_ball_angle)
        self.feature = 8 * p1.long() + 4 * p2.long() + 2 * p3.long() + p4.long()
        self.monitor = torch.cat([self.pose, self.ball_pos, self.ball_vel], -1)
        dist = (self.ball_pos - self.pose[:, :2]).norm(dim=-1)
        angle = torch.where(p1, b[:, 0].abs(), torch.full_like(dist, math.pi))
        task = torch.where(scored == 0, 0.0, torch.where(scored.float() == self.attack, rw.goal, rw.own_goal))
        if rw.dense == "absolute":
            dense = -(rw.distance * dist + rw.angle * angle)
        else:
            dense = rw.distance * (self.prev_dist - dist) + rw.angle * (self.prev_angle - angle)
        self.reward = rw.step + task + dense
        self.prev_dist, self.prev_angle = dist, angle


class NumpySoccer:
    """Robot-by-robot Python/NumPy version of the primitive step (+ perception), R = 1."""

    def __init__(self, config: SoccerConfig, num_fields: int, noisy: bool | None = None, seed: int = 0):
        ref = TorchSoccer(config, 1, "cpu", noisy=False)
        self.cfg = config
        self.N = num_fields
        self.noisy = config.noise if noisy is None else noisy
        self.rng = np.random.default_rng(seed)
        self.table = ref.table.double().numpy()
        self.odo_table = ref.odo_table.double().numpy()
        self.seg = ref.seg.double().numpy()
        self.posts = ref.posts.double().numpy()
        self.landmarks = ref.landmarks.double().numpy()
        self.kpx = ref.kpx.double().numpy()
        self.hl, self.hw, self.ghw, self.post_r = ref.hl, ref.hw, ref.ghw, ref.post_r
        self.cv_decay = ref.cv_decay
        N = num_fields
        self.pose, self.ball_pos, self.ball_vel = np.zeros((N, 3)), np.zeros((N, 2)), np.zeros((N, 2))
        self.cmd_buf = np.full(N, STAND, dtype=np.int64)
        self.head = np.zeros(N, dtype=np.int64)
        self.pan, self.scan_dir = np.zeros(N), np.ones(N)
        self.rec, self.lmap = np.zeros((N, 9, 4)), np.zeros((N, 9, 4))
        self.feature = np.zeros(N, dtype=np.int64)
        self.monitor, self.reward = np.zeros((N, 7)), np.zeros(N)
        self.goal = np.zeros(N, dtype=np.int64)
        self.prev_dist, self.prev_angle = np.zeros(N), np.zeros(N)
        self.t = np.zeros(N, dtype=np.int64)
        self.attack = np.ones(N)

    @classmethod
    def from_sim(cls, sim, seed: int = 0) -> NumpySoccer:
        ref = cls(sim.config, sim.num_fields, noisy=sim.noise, seed=seed)
        st = sim.state
        ref.pose = st.pose.double().cpu().numpy().copy()
        ref.ball_pos, ref.ball_vel = st.ball_pos.double().cpu().numpy().copy(), st.ball_vel.double().cpu().numpy().copy()
        ref.cmd_buf = st.cmd_buf[:, 0].long().cpu().numpy().copy()
        ref.head = st.head_cmd.long().cpu().numpy().copy()
        ref.pan, ref.scan_dir = st.pan.double().cpu().numpy().copy(), st.scan_dir.double().cpu().numpy().copy()
        ref.rec, ref.lmap = st.rec.double().cpu().numpy().copy(), st.lmap.double().cpu().numpy().copy()
        ref.goal = st.goal.long().cpu().numpy().copy()
        ref.prev_dist, ref.prev_angle = st.prev_dist.double().cpu().numpy().copy(), st.prev_angle.double().cpu().numpy().copy()
        ref.t = st.t.long().cpu().numpy().copy()
        ref.attack = st.attack.double().cpu().numpy().copy()
        return ref

    def state_dict(self) -> dict[str, torch.Tensor]:
        f = lambda a: torch.as_tensor(a, dtype=torch.float32)  # noqa: E731
        return {"pose": f(self.pose), "ball_pos": f(self.ball_pos), "ball_vel": f(self.ball_vel), "pan": f(self.pan),
                "rec": f(self.rec), "lmap": f(self.lmap), "feature": torch.as_tensor(self.feature), "monitor": f(self.monitor),
                "reward": f(self.reward), "goal": torch.as_tensor(self.goal), "t": torch.as_tensor(self.t)}

    # per-robot helpers (plain floats)
    def _push_out(self, x: float, y: float, radius: float) -> tuple[float, float]:
        if abs(x) <= self.hl - radius - self.post_r and abs(y) <= self.hw - radius:
            return x, y
        y = min(max(y, radius - self.hw), self.hw - radius)
        if abs(x) > self.hl - radius - self.post_r:
            k0, c0 = (2, 0) if x > 0 else (7, 2)
            for _ in range(2):
                for k in range(k0, k0 + 5):
                    ax, ay, tx, ty, nx, ny, L, _e = self.seg[k]
                    lam = (x - ax) * tx + (y - ay) * ty
                    if 0 <= lam <= L:
                        sd = (x - ax) * nx + (y - ay) * ny
                        if -radius < sd < radius:
                            x, y = x + nx * (radius - sd), y + ny * (radius - sd)
                for k in range(c0, c0 + 2):
                    cx, cy, cr = self.posts[k]
                    mx, my = x - cx, y - cy
                    rr = cr + radius
                    d2 = mx * mx + my * my
                    if d2 < rr * rr:
                        d = math.sqrt(d2)
                        if d > 1e-9:
                            x, y = cx + mx * rr / d, cy + my * rr / d
        return x, y

    @staticmethod
    def _circle_hit(px, py, dx, dy, cx, cy, rr):
        mx, my = px - cx, py - cy
        b = mx * dx + my * dy
        if b >= 0:
            return 2.0
        cc = mx * mx + my * my - rr * rr
        if cc <= 0:
            return 0.0
        aa = dx * dx + dy * dy
        disc = b * b - aa * cc
        return (-b - math.sqrt(disc)) / aa if disc >= 0 else 2.0

    def _first_hit(self, px, py, dx, dy, r, rx, ry):
        best, nb, eb = 2.0, (0.0, 0.0), self.cfg.ball.robot_restitution
        t = self._circle_hit(px, py, dx, dy, rx, ry, self.cfg.robot.radius + r)
        if t <= 1.0:
            hx, hy = px + dx * t - rx, py + dy * t - ry
            hn = max(math.hypot(hx, hy), 1e-9)
            best, nb = t, (hx / hn, hy / hn)
        for ax, ay, tx, ty, nx, ny, L, es in self.seg:
            dn = dx * nx + dy * ny
            if dn < 0:
                sd = (px - ax) * nx + (py - ay) * ny
                if sd > -r:
                    t = (sd - r) / -dn if sd > r else 0.0
                    if t < best:
                        lam = (px + dx * t - ax) * tx + (py + dy * t - ay) * ty
                        if 0 <= lam <= L:
                            best, nb, eb = t, (nx, ny), es
        for cx, cy, cr in self.posts:
            t = self._circle_hit(px, py, dx, dy, cx, cy, cr + r)
            if t < best:
                hx, hy = px + dx * t - cx, py + dy * t - cy
                hn = max(math.hypot(hx, hy), 1e-9)
                best, nb, eb = t, (hx / hn, hy / hn), self.cfg.ball.restitution
        return best, nb, eb

    def _ball_substep(self, px, py, vx, vy, h, rx, ry):
        cb = self.cfg.ball
        speed = math.hypot(vx, vy)
        if speed <= 0:
            return px, py, vx, vy
        ux, uy = vx / speed, vy / speed
        dist = speed * h - 0.5 * cb.friction * h * h
        ns = speed - cb.friction * h
        if ns <= 0:
            dist, ns = speed * speed / (2 * cb.friction), 0.0
        ex, ey = px + ux * dist, py + uy * dist
        lx, ly = self.hl - cb.radius - self.post_r, self.hw - cb.radius
        if abs(px) <= lx and abs(py) <= ly and abs(ex) <= lx and abs(ey) <= ly:
            if self._circle_hit(px, py, ex - px, ey - py, rx, ry, self.cfg.robot.radius + cb.radius) > 1:
                return ex, ey, ux * ns, uy * ns
        rem, scale = dist, 1.0
        for _ in range(4):
            if rem > 0:
                t, (nx, ny), e = self._first_hit(px, py, ux * rem, uy * rem, cb.radius, rx, ry)
                if t > 1:
                    px, py, rem = px + ux * rem, py + uy * rem, 0.0
                else:
                    px, py = px + ux * rem * t, py + uy * rem * t
                    dn = ux * nx + uy * ny
                    ndx, ndy = ux - (1 + e) * dn * nx, uy - (1 + e) * dn * ny
                    k = math.hypot(ndx, ndy)
                    if k < 1e-6:
                        rem, scale = 0.0, 0.0
                    else:
                        ux, uy = ndx / k, ndy / k
                        rem, scale = rem * (1 - t) * k, scale * k
        return px, py, ux * ns * scale, uy * ns * scale

    def step(self, cmd: np.ndarray) -> None:
        for i in range(self.N):
            self._step_robot(i, int(cmd[i]))

    def _step_robot(self, i: int, new_cmd: int) -> None:
        cfg, r, per, fe, rw = self.cfg, self.cfg.robot, self.cfg.perception, self.cfg.features, self.cfg.rewards
        ex = int(self.cmd_buf[i])
        self.cmd_buf[i] = min(max(new_cmd, 0), len(self.table) - 1)
        dx, dy, dth = self.table[ex]
        if self.noisy and dx * dx + dy * dy + dth * dth > 0:
            n = self.rng.standard_normal(3)
            dx += n[0] * (r.motion_noise_rel[0] * abs(dx) + r.motion_noise_abs[0])
            dy += n[1] * (r.motion_noise_rel[1] * abs(dy) + r.motion_noise_abs[1])
            dth += n[2] * (r.motion_noise_rel[2] * abs(dth) + r.motion_noise_abs[2])
        x0, y0, th0 = self.pose[i]
        mid = th0 + 0.5 * dth
        x, y = x0 + dx * math.cos(mid) - dy * math.sin(mid), y0 + dx * math.sin(mid) + dy * math.cos(mid)
        x, y = self._push_out(x, y, r.radius)
        vx, vy = (x - x0) / r.step_time, (y - y0) / r.step_time
        th = (th0 + dth + math.pi) % (2 * math.pi) - math.pi
        bx, by = self.ball_pos[i]
        bvx, bvy = self.ball_vel[i]
        contact = r.radius + cfg.ball.radius
        c, s = math.cos(th), math.sin(th)
        if ex == KICK:
            u, v = c * (bx - x) + s * (by - y), -s * (bx - x) + c * (by - y)
            if math.hypot(u, v) <= contact + r.kick_reach and abs(math.atan2(v, u)) <= r.kick_half_angle:
                speed, ang = r.kick_speed, th
                if self.noisy:
                    nk = self.rng.standard_normal(2)
                    speed, ang = max(speed * (1 + r.kick_speed_noise * nk[0]), 0.0), ang + r.kick_dir_noise * nk[1]
                bvx, bvy = speed * math.cos(ang), speed * math.sin(ang)
        ddx, ddy = bx - x, by - y
        dist = math.hypot(ddx, ddy)
        if dist < contact:
            nx, ny = (ddx / dist, ddy / dist) if dist > 1e-9 else (c, s)
            bx, by = x + nx * contact, y + ny * contact
            vn, bvn = (vx * nx + vy * ny) * r.push_gain, bvx * nx + bvy * ny
            if vn > bvn:
                bvx, bvy = bvx + (vn - bvn) * nx, bvy + (vn - bvn) * ny
            qx, qy = self._push_out(bx, by, cfg.ball.radius)
            if (qx - bx) ** 2 + (qy - by) ** 2 > 0:
                bx, by = qx, qy
                mx, my = bx - x, by - y
                dm = math.hypot(mx, my)
                if 1e-9 < dm < contact:
                    x, y = self._push_out(bx - mx * contact / dm, by - my * contact / dm, r.radius)
        h = r.step_time / cfg.ball.substeps
        for _ in range(cfg.ball.substeps):
            bx, by, bvx, bvy = self._ball_substep(bx, by, bvx, bvy, h, x, y)
        self.pose[i] = (x, y, th)
        self.ball_pos[i], self.ball_vel[i] = (bx, by), (bvx, bvy)
        scored = 0
        if self.goal[i] == 0 and abs(by) < self.ghw:
            if bx > self.hl + cfg.ball.radius:
                scored = 1
            elif bx < -(self.hl + cfg.ball.radius):
                scored = -1
            self.goal[i] = scored
        # perception: odometry, head, detection, local map
        tx, ty, ch, sh = self.odo_table[ex] if per.odometry else (0.0, 0.0, 1.0, 0.0)
        rec = self.rec[i]
        ux, uy = rec[:, 0] - tx, rec[:, 1] - ty
        rec[:, 0], rec[:, 1] = ch * ux + sh * uy, -sh * ux + ch * uy
        rec[:, 3] *= self.cv_decay
        rec[rec[:, 3] < per.forget_cv, 3] = 0.0
        mode = int(self.head[i])
        tr = rec[1 if mode == HEAD_GOAL else 0]
        pan, sd = self.pan[i], self.scan_dir[i]
        if (mode in (HEAD_AUTO, HEAD_GOAL) and tr[3] >= per.track_cv) or mode == HEAD_FORWARD:
            target = 0.0 if mode == HEAD_FORWARD else min(max(math.atan2(tr[1], tr[0]), -per.pan_limit), per.pan_limit)
            pan += min(max(target - pan, -per.pan_speed), per.pan_speed)
        else:
            pan += sd * per.pan_speed
            if pan >= per.pan_limit:
                pan, sd = per.pan_limit, -1.0
            if pan <= -per.pan_limit:
                pan, sd = -per.pan_limit, 1.0
        self.pan[i], self.scan_dir[i] = pan, sd
        cp, sp = math.cos(pan), math.sin(pan)
        att = self.attack[i]
        world = [(bx, by), (att * self.hl, 0.0), (-att * self.hl, 0.0)] + [tuple(w) for w in self.landmarks]
        tanh = math.tan(per.fov / 2)
        for o, (wx, wy) in enumerate(world):
            rx, ry = wx - x, wy - y
            u, v = c * rx + s * ry, -s * rx + c * ry
            uc, vc = cp * u + sp * v, -sp * u + cp * v
            d2 = u * u + v * v + 1e-12
            d = math.sqrt(d2)
            goal = o in (1, 2)
            big = self.kpx[o] * abs(rx) - per.min_pixels * d2 * d if goal else self.kpx[o] - per.min_pixels * d2
            if min(uc, tanh * uc - abs(vc), big) > 0:
                px = self.kpx[o] * abs(rx) / (d2 * d) if goal else self.kpx[o] / d2
                pm, ru, rv = min(px, per.image_width * per.image_height), u, v
                if self.noisy:
                    nb, nd, ns = self.rng.standard_normal(3)
                    k = max(1 + per.distance_noise * nd, 1e-3 / d)
                    cb, sb = math.cos(per.bearing_noise * nb), math.sin(per.bearing_noise * nb)
                    ru, rv = k * (u * cb - v * sb), k * (v * cb + u * sb)
                    pm = max(pm * (1 + per.size_noise * ns), 0.0)
                rec[o] = (ru, rv, pm, 1.0)
            lm = self.lmap[i, o]
            if rec[o, 3] > 0:
                lm[:] = (math.atan2(rec[o, 1], rec[o, 0]), math.hypot(rec[o, 0], rec[o, 1]), rec[o, 2], rec[o, 3])
            else:
                lm[:] = 0.0
        b, g = self.lmap[i, 0], self.lmap[i, 1]
        p1 = b[3] >= fe.found_cv
        p2 = p1 and b[1] <= fe.near_distance and abs(b[0]) <= fe.near_angle
        diff = abs((g[0] - b[0] + math.pi) % (2 * math.pi) - math.pi)
        p3 = p1 and g[3] >= fe.goal_cv and b[1] <= fe.behind_distance and diff <= fe.behind_angle
        p4 = p3 and b[1] <= fe.aligned_distance and diff <= fe.aligned_angle and abs(b[0]) <= fe.aligned_ball_angle
        self.feature[i] = 8 * p1 + 4 * p2 + 2 * p3 + p4
        self.monitor[i] = (x, y, th, bx, by, bvx, bvy)
        dist = math.hypot(bx - x, by - y)
        angle = abs(b[0]) if p1 else math.pi
        task = 0.0 if scored == 0 else (rw.goal if scored == att else rw.own_goal)
        if rw.dense == "absolute":
            dense = -(rw.distance * dist + rw.angle * angle)
        else:
            dense = rw.distance * (self.prev_dist[i] - dist) + rw.angle * (self.prev_angle[i] - angle)
        self.reward[i] = rw.step + task + dense
        self.prev_dist[i], self.prev_angle[i] = dist, angle
        self.t[i] += 1
