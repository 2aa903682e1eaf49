"""A scripted Push-T expert: sample push primitives, simulate them, walk around the T, push, replan.

One *primitive* is: walk to a contact point just outside the T's outline (on a visibility-graph path
around the T), settle, push along a direction near the inward normal for k steps of st px, back off.
Each replan samples contacts along the outline, simulates every (contact, direction, length) in a private
simulator from the current state, scores it by the mean distance of the T's 8 keypoints to the goal's,
re-checks the best few under +-jitter px of start error (worst case), and executes the winner. Near the
goal (mean keypoint error < 10 px) it pushes in smaller steps and re-ranks by predicted coverage, the
benchmark's own metric. After a push the agent backs off out of contact, so the T lies still while the
agent walks to the next contact (gym-pusht's damping 0 stops a body as soon as nothing pushes it) and the
prediction made from the current state holds.
Closed loop: pymunk is not bit-reproducible between a fresh and a restored space (contact caches), so
predictions drift by a few px and the expert replans after every primitive.

Simulator pitfalls handled here: restore the block's angle before its position (pymunk rotates about the
centre of gravity); iterate ``sim._block_shapes`` (ordered), never ``body.shapes`` (a set: its order
changes between processes); the space cannot be deep-copied, so state is saved and restored by hand.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np
import pymunk
import shapely.geometry as sg
from shapely.ops import nearest_points, unary_union

from gym_pusht.envs.pusht import PushTEnv as _Sim   # the simulator class whose bodies the planner copies

R_AGENT = 15.0                          # the agent is a disc of radius 15 px
LO, HI = 5 + R_AGENT + 2, 506 - R_AGENT - 2  # targets that keep the agent off the walls
KP, KV, DT, SUBSTEPS = 100.0, 20.0, 0.01, 10  # gym-pusht's PD gains and physics steps per env step


@dataclass
class ExpertConfig:
    n_points: int = 24                                  # contacts sampled along the T's outline per replan
    angles: tuple[float, ...] = (-0.5, 0.0, 0.5)        # push direction offsets from the inward normal (rad)
    pushes: tuple[tuple[float, tuple[int, ...]], ...] = ((8.0, (2, 4)), (14.0, (3, 6)))  # (px/step, lengths)
    fine_below: float = 10.0                            # mean keypoint error (px) under which to push finely
    fine_pushes: tuple[tuple[float, tuple[int, ...]], ...] = ((4.0, (2, 3, 4)), (8.0, (1, 2)))
    jitter: float = 3.0                                 # start error (px, tangential) a push must survive
    robust_top: int = 10                                # best nominal candidates re-checked under jitter
    standoff: float = 3.0                               # gap between agent and T at a push start (px)
    nav_step: float = 30.0                              # px per step walking around the T
    approach_step: float = 10.0                         # px per step on the final approach along the normal
    backoff: float = 6.0                                # after a push: one push step back, then this many px out along the normal


def clip(p: np.ndarray) -> np.ndarray:
    return np.clip(p, LO, HI)


def rot(v: np.ndarray, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])  # gym-pusht's fixed goal (x, y, angle)


class PlannerSim:
    """gym-pusht's bodies in a private pymunk space, without its contact-counting callback (a third
    of the planning time)."""

    def __init__(self):
        self.space = space = pymunk.Space()
        space.gravity, space.damping = (0, 0), 0.0
        walls = [((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)), ((5, 506), (506, 506))]
        space.add(*[_Sim.add_segment(space, a, b, 2) for a, b in walls])
        self.agent = _Sim.add_circle(space, (256, 400), 15)
        self.block, self._block_shapes = _Sim.add_tee(space, (256, 300), 0)


class Planner:
    """A private gym-pusht simulator with save/restore, fast PD steps and the keypoint cost."""

    def __init__(self):
        self.sim = PlannerSim()
        self.local_kp = np.array([tuple(v) for sh in self.sim._block_shapes for v in sh.get_vertices()])  # (8, 2)
        gp = GOAL_POSE
        self.goal_kp = self.world_kp(gp[:2], gp[2])  # (8, 2); the goal pose is fixed in gym-pusht
        kp = self.goal_kp
        self.goal_poly = unary_union([sg.Polygon(kp[:4]), sg.Polygon(kp[4:])])

    def world_kp(self, pos, angle) -> np.ndarray:
        c, s = np.cos(angle), np.sin(angle)
        return self.local_kp @ np.array([[c, s], [-s, c]]) + np.asarray(pos)  # (8, 2)

    def cost(self, sim) -> float:
        """Mean distance (px) of the T's keypoints to the goal's."""
        kp = self.world_kp(sim.block.position, sim.block.angle)
        return float(np.linalg.norm(kp - self.goal_kp, axis=1).mean())

    def coverage(self, sim) -> float:
        """gym-pusht's coverage (area of block ∩ goal over goal area) of the planner's block pose."""
        return t_polygon(sim).intersection(self.goal_poly).area / self.goal_poly.area

    @staticmethod
    def save(sim) -> tuple:
        a, b = sim.agent, sim.block
        return (tuple(a.position), tuple(a.velocity), tuple(b.position), tuple(b.velocity), float(b.angle),
                float(b.angular_velocity))

    def restore(self, s: tuple) -> None:
        a, b = self.sim.agent, self.sim.block
        b.angle = s[4]  # angle BEFORE position: pymunk rotates about the centre of gravity
        a.position, a.velocity, b.position, b.velocity = s[0], s[1], s[2], s[3]
        b.angular_velocity = s[5]

    def step(self, tx: float, ty: float) -> None:
        """One env step towards target (tx, ty): gym-pusht's PD control, in plain floats. The agent is
        kinematic, so its position integrates its velocity exactly (p += v dt): tracked here, not read back."""
        ag, space = self.sim.agent, self.sim.space
        px, py = ag.position
        vx, vy = ag.velocity
        for _ in range(SUBSTEPS):
            vx += (KP * (tx - px) - KV * vx) * DT
            vy += (KP * (ty - py) - KV * vy) * DT
            ag.velocity = (vx, vy)
            space.step(DT)
            px += vx * DT
            py += vy * DT

    def push_costs(self, s0: tuple, start: np.ndarray, d: np.ndarray, st: float, k: int,
                   score=None) -> list[float]:
        """Costs after each of k push steps of st px along d, starting at rest at ``start``."""
        self.restore(s0)
        self.sim.agent.position = (float(start[0]), float(start[1]))
        self.sim.agent.velocity = (0.0, 0.0)
        out = []
        for i in range(k):
            tx, ty = clip(start + d * st * (i + 1))
            self.step(float(tx), float(ty))
            out.append((score or self.cost)(self.sim))
        return out


def t_polygon(sim) -> sg.Polygon:
    """The T as one shapely polygon (its two boxes unioned, in a fixed order)."""
    boxes = [sg.Polygon([tuple(sim.block.local_to_world(v)) for v in sh.get_vertices()]) for sh in sim._block_shapes]
    return unary_union([b.buffer(0.05, join_style=2) for b in boxes])


def contacts(poly: sg.Polygon, n: int, rng: np.random.Generator):
    """n (point, outward unit normal) pairs evenly spaced along the outline, at a random phase."""
    ring = poly.exterior
    L = ring.length
    for s in (np.arange(n) + rng.uniform()) / n * L:
        p = np.array(ring.interpolate(s).coords[0])
        t = np.array(ring.interpolate((s + 1.0) % L).coords[0]) - p
        t /= np.linalg.norm(t) + 1e-9
        normal = np.array([t[1], -t[0]])
        if poly.contains(sg.Point(p + 2 * normal)):
            normal = -normal
        yield p, normal


def shortest_path(a, b, obstacle, nodes) -> list[np.ndarray] | None:
    """Dijkstra on the visibility graph of {a, b, nodes} around ``obstacle``; waypoints after a, or None."""
    pts = [np.asarray(a, float), np.asarray(b, float)] + [np.asarray(q, float) for q in nodes]
    free = lambda i, j: not sg.LineString([pts[i], pts[j]]).intersects(obstacle)  # noqa: E731
    dist, prev, done, pq = {0: 0.0}, {}, set(), [(0.0, 0)]
    while pq:
        d0, i = heapq.heappop(pq)
        if i in done:
            continue
        done.add(i)
        if i == 1:
            break
        for j in range(len(pts)):
            if j not in done and free(i, j):
                nd = d0 + float(np.linalg.norm(pts[i] - pts[j]))
                if nd < dist.get(j, np.inf):
                    dist[j], prev[j] = nd, i
                    heapq.heappush(pq, (nd, j))
    if 1 not in prev:
        return None
    path = [1]
    while path[-1] != 0:
        path.append(prev[path[-1]])
    return [pts[i] for i in reversed(path[:-1])]


def densify(start, waypoints, step: float) -> list[np.ndarray]:
    """Targets at most ``step`` px apart along start -> waypoints (start excluded)."""
    out, cur = [], np.asarray(start, float)
    for w in waypoints:
        seg = w - cur
        k = max(1, int(np.ceil(np.linalg.norm(seg) / step)))
        out += [cur + seg * (i + 1) / k for i in range(k)]
        cur = w
    return out


class PushTExpert:
    """Scripted oracle policy: ``reset()``, ``act(obs) -> (2,) target``. Reads ``env.sim``'s state."""

    def __init__(self, env, cfg: ExpertConfig | None = None, seed: int | None = None):
        self.env = env
        self.cfg = cfg or ExpertConfig()
        self.seed = seed
        self.planner = Planner()
        self.queue: list[np.ndarray] = []
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self.queue = []
        seed = self.seed if self.seed is not None else getattr(self.env, "episode_seed", None)
        self.rng = np.random.default_rng(seed)

    def act(self, obs=None) -> np.ndarray:
        if not self.queue:
            self.queue = self.plan()
        return self.queue.pop(0).astype(np.float32)

    # ---- planning --------------------------------------------------------------------------------
    def choose_push(self, sim, poly):
        """The (start, normal, direction, k, st) with the lowest worst-case predicted cost."""
        cfg, P = self.cfg, self.planner
        s0 = P.save(sim)
        ray_obstacle = poly.buffer(R_AGENT + 1.0)
        c0 = P.cost(sim)
        pushes = cfg.fine_pushes if c0 < cfg.fine_below else cfg.pushes
        nominal = []  # (cost, start, n, d, k, st)
        for p, n in contacts(poly, cfg.n_points, self.rng):
            start = p + n * (R_AGENT + cfg.standoff)
            if not (LO <= start[0] <= HI and LO <= start[1] <= HI):
                continue
            if sg.LineString([start + n * 60, start]).intersects(ray_obstacle):
                continue  # not reachable straight along the normal
            for ang in cfg.angles:
                d = -rot(n, ang)
                for st, ks in pushes:
                    costs = P.push_costs(s0, start, d, st, max(ks))
                    nominal += [(costs[k - 1], start, n, d, k, st) for k in ks]
        if not nominal:
            return None
        nominal.sort(key=lambda c: c[0])
        fine = c0 < cfg.fine_below
        # near the goal, re-rank the best few by worst-case predicted coverage (the benchmark's metric)
        score = (lambda u: -P.coverage(u)) if fine else None
        best = None
        for c, start, n, d, k, st in nominal[: cfg.robust_top]:
            tang = np.array([-n[1], n[0]])
            worst = P.push_costs(s0, start, d, st, k, score)[-1] if fine else c
            for jit in (cfg.jitter, -cfg.jitter):
                worst = max(worst, P.push_costs(s0, start + tang * jit, d, st, k, score)[-1])
            if best is None or worst < best[0]:
                best = (worst, start, n, d, k, st)
        self.predicted = best[0]  # worst-case predicted cost (or -coverage), for diagnostics
        return best[1:]

    def plan(self) -> list[np.ndarray]:
        cfg, sim = self.cfg, self.env.sim
        poly = t_polygon(sim)
        choice = self.choose_push(sim, poly)
        agent = np.array(sim.agent.position)
        if choice is None:  # no reachable contact (T jammed in a corner): wander towards the centre
            return [clip(agent + (np.array([256.0, 256.0]) - agent) * 0.2)]
        start, n, d, k, st = choice
        nav = []
        if np.linalg.norm(agent - start) >= 4:
            obstacle = poly.buffer(R_AGENT + 2.0)
            nodes = [clip(np.array(q)) for q in poly.buffer(R_AGENT + 12.0, join_style=2).exterior.coords[:-1]]
            nodes.append(clip(start + n * 40))
            far = clip(start + n * 30)
            pre, a = [], agent
            if obstacle.contains(sg.Point(a)) or obstacle.boundary.distance(sg.Point(a)) < 1.0:
                # touching the T: first step straight away from its nearest surface point
                q = np.array(nearest_points(poly.exterior, sg.Point(a))[0].coords[0])
                v = (a - q) / (np.linalg.norm(a - q) + 1e-9)
                a = clip(q + v * (R_AGENT + 6.0))
                pre = [a]
            path = pre + (shortest_path(a, far, obstacle, nodes) or [far])
            cur = agent
            for w in path:  # walk, holding each corner for one step
                nav += densify(cur, [w], cfg.nav_step) + [w]
                cur = w
            nav += densify(far, [start], cfg.approach_step)
        push = [clip(start + d * st * (i + 1)) for i in range(k)]
        back = clip(start + d * st * (k - 1) + n * cfg.backoff)
        return nav + [start, start] + push + [back]
