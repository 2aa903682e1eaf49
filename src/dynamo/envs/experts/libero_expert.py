"""A scripted expert for the ten LIBERO Goal tasks (dynamo.envs.libero_goal), driven by privileged simulator state.

It reads the grip site's pose and velocity, the objects' bodies and the regions' sites from the live simulator
(``env.sim``) and the drawer / knob joints from ``env.state()``. Each goal is a short generator of actions
(``PLANS``) built from a few shared moves: ``goto`` (optionally through via points), ``gripper``, ``pick``,
``place``, ``open_drawer``, ``push``. Deterministic: nothing random, every decision is a function of the state.

Control. robosuite 1.4's OSC_POSE takes deltas in the world frame (the Panda's base is not rotated): goal position
= grip site + 0.05 m * a[:3], goal orientation = R(0.5 rad * a[3:6]) @ current (a zero rotation keeps the last
goal). With kp 150 / critical damping the hand lags its goal and settles at ~1.5 cm/step for |a| = 1, so each
action is a P-D law on the grip site: a[:3] = 30 (target - p) - 30 v (v in m/step), its norm capped at a speed that
grows with the hand's own speed (from 0.3 at rest: moves start on a short ramp, no jumps), and likewise for the
orientation toward ``ex.R``. A path through via points is followed by chasing the point 6 cm ahead along it, which
rounds its corners. The gripper (it moves by the sign of a[6]) is closed until the fingers stop (~10 steps).

Grip-site frame (``DOWN``): z points down, the fingers open along x = world y. The hand is 20 cm long along the
fingers' axis and ~5 cm thick; the fingertips reach ~3.5 cm below the palm. The strategies follow from that:

- bowl (5.6 g, its wall 2.6 mm thick): pinch the rim on its +y side, 4.7 cm out from its origin, 3.1 cm up;
- wine bottle (15.8 cm tall): by the neck just under its top (lower, the palm would land on the top), fingers
  along x so the hand stays clear of the rack beside it; set down on the cabinet's top at its corner nearest the
  robot (at full reach the arm is sluggish); dropped ~3 cm over the rack's top shelf next to its post, where it
  lies down against the stop (LIBERO's region is a slab along the shelf);
- drawers: the hand turned sideways (pointing -y, fingers vertical) clamps the handle bar and pulls (a hand
  coming down from above would hit the handle above it); for "bowl in the top drawer" the drawer is opened
  ~14.5 cm: opened, it overhangs the bowl, so the hand comes down beside the bowl and slides in over its rim, and
  once it holds the bowl, lifts it 1.5 cm and backs out from under the drawer before rising; the bowl goes down
  midway between the cabinet's top board and the drawer's front;
- stove: grasp the knob's bar over its axis and turn the wrist until LIBERO's 0.5 rad;
- plate: pushed with the closed fingers leaning forward over it (it sits 3 cm in front of the drawer handles, so
  the fingers come down left of them and slide in low), first straight ahead past the bowl, then bending onto the
  region; it usually rides up on the cream cheese at the end (still on the table: LIBERO counts it).
"""

from __future__ import annotations

import mujoco
import numpy as np

OPEN, CLOSE = -1.0, 1.0
DT = 0.05             # control period (s)
POS_GAIN = 30.0       # action per metre of position error
VEL_GAIN = 30.0       # action per metre/step of grip-site velocity (damping)
ROT_GAIN = 3.0        # action per radian of orientation error
ANG_GAIN = 3.0        # action per radian/step of angular velocity
OSC_SPEED = 0.0153    # m/step the OSC settles to at a constant |a| = 1 (0.05 m * kp / kd / 20 Hz)
OSC_TURN = 0.153      # rad/step it turns at at a constant |a| = 1 (0.5 rad * kp / kd / 20 Hz)
RAMP = 0.3            # speed cap (action norm) of a hand at rest
LOOKAHEAD = 0.06      # m: how far ahead along a path with via points the hand aims (rounds its corners)
DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # grip site: down, fingers along world y


def rot_z(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(th: float) -> np.ndarray:
    c, s = np.cos(th), np.sin(th)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


SIDE = rot_x(-np.pi / 2) @ DOWN     # pointing along -y (into the cabinet's drawers), fingers opening along z


def rotvec(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of a rotation matrix."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(-1))
    if q[0] < 0:
        q = -q
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def cap(v: np.ndarray, m: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v * (m / n) if n > m else v


def chase(path: list, p: np.ndarray, look: float) -> np.ndarray:
    """The point ``look`` further along the polyline ``path`` than its nearest point to ``p``."""
    best = (np.inf, 0, 0.0)
    for i, (a, b) in enumerate(zip(path[:-1], path[1:])):
        ab = b - a
        t = float(np.clip((p - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0))
        d = float(np.linalg.norm(a + t * ab - p))
        if d < best[0]:
            best = (d, i, t)
    _, i, t = best
    s = look + t * float(np.linalg.norm(path[i + 1] - path[i]))
    for a, b in zip(path[i:-1], path[i + 1:]):
        n = float(np.linalg.norm(b - a))
        if s <= n:
            return a + (b - a) * (s / max(n, 1e-12))
        s -= n
    return path[-1]


class LiberoGoalExpert:
    """``reset()`` after ``env.reset()`` (reads ``env.goal``), then ``act(obs)`` -> (7,) float32 in [-1, 1]."""

    def __init__(self, env):
        self.env = env
        self.sim = env.sim
        self._gen = None

    # ---- scene ------------------------------------------------------------------------------------
    def pos(self) -> np.ndarray:
        return np.array(self.sim.data.get_site_xpos("gripper0_grip_site"), dtype=np.float64)

    def rot(self) -> np.ndarray:
        return np.array(self.sim.data.get_site_xmat("gripper0_grip_site"), dtype=np.float64).reshape(3, 3)

    def body(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.get_body_xpos(name), dtype=np.float64)

    def site(self, name: str) -> np.ndarray:
        return np.array(self.sim.data.get_site_xpos(name), dtype=np.float64)

    def fingers(self) -> float:
        q = self.env.state()[7:9]
        return float(q[0] - q[1])

    # ---- contract ---------------------------------------------------------------------------------
    def reset(self):
        self.goal = int(self.env.goal)
        self.grip = OPEN
        self.R = DOWN.copy()          # the hand's wanted orientation (the grip site's, in the world)
        self.hold = self.pos()        # where to stay when a plan is done
        self._gen = PLANS[self.goal](self)

    def act(self, obs) -> np.ndarray:
        try:
            return next(self._gen)
        except StopIteration:
            return self.action(self.hold)

    # ---- moves ------------------------------------------------------------------------------------
    def action(self, target, speed: float = 1.0) -> np.ndarray:
        """The P-D action toward ``target`` and ``self.R``, the gripper at ``self.grip``."""
        d = self.sim.data
        v = np.asarray(d.get_site_xvelp("gripper0_grip_site")) * DT
        w = np.asarray(d.get_site_xvelr("gripper0_grip_site")) * DT
        a = np.zeros(7)
        # speed caps rising with the hand's speed: moves start on a short ramp instead of a jump
        lim = min(speed, RAMP + float(np.linalg.norm(v)) / OSC_SPEED)
        a[:3] = cap(POS_GAIN * (np.asarray(target) - self.pos()) - VEL_GAIN * v, lim)
        lim = min(1.0, RAMP + float(np.linalg.norm(w)) / OSC_TURN)
        a[3:6] = cap(ROT_GAIN * rotvec(self.R @ self.rot().T) - ANG_GAIN * w, lim)
        a[6] = self.grip
        return np.clip(a, -1.0, 1.0).astype(np.float32)

    def goto(self, target, tol: float = 0.01, speed: float = 1.0, timeout: int = 80, rot_tol: float = 0.1,
             until=None, via=()):
        """Move the grip site to ``target`` (a point, or a function returning one each step), through the points
        ``via`` (rounding their corners), until within ``tol`` of ``target`` (and the hand within ``rot_tol``
        of ``self.R``) or ``until()`` holds."""
        start = self.pos()
        for _ in range(timeout):
            pts = [np.asarray(q() if callable(q) else q, dtype=np.float64) for q in (*via, target)]
            if np.linalg.norm(pts[-1] - self.pos()) < tol and np.linalg.norm(rotvec(self.R @ self.rot().T)) < rot_tol:
                break
            if until is not None and until():
                break
            self.hold = pts[-1]
            yield self.action(chase([start, *pts], self.pos(), LOOKAHEAD) if via else pts[-1], speed)

    def gripper(self, g: float, steps: int = 12):
        """Open / close, holding still, until the fingers stop moving (at most ``steps`` steps)."""
        self.grip = g
        last = self.fingers()
        for i in range(steps):
            yield self.action(self.hold, 0.5)
            f = self.fingers()
            if i >= 3 and abs(f - last) < 0.0008:
                break
            last = f

    def pick(self, point, speed: float = 1.0):
        """Open, come down on ``point`` (function) from 8 cm above it, close (``place`` lifts)."""
        yield from self.goto(lambda: point() + [0.0, 0.0, 0.08], tol=0.02, speed=speed)
        yield from self.goto(point, tol=0.006, speed=0.6)
        yield from self.gripper(CLOSE)

    def place(self, point, speed: float = 1.0, clear: float = 0.06, retreat: float = 0.08):
        """Carry to ``clear`` above ``point`` (function; straight up first where that is higher than the hand),
        lower onto it, open, back off upward."""
        above = lambda: point() + [0.0, 0.0, clear]
        p = self.pos()
        rise = [np.r_[p[:2], above()[2]]] if p[2] < above()[2] - 0.03 else []
        yield from self.goto(above, tol=0.015, speed=speed, via=rise)
        yield from self.goto(point, tol=0.008, speed=0.5)
        yield from self.gripper(OPEN, 4)
        yield from self.goto(self.pos() + [0.0, 0.0, retreat], tol=0.02, speed=speed)


# ---- pick and place ---------------------------------------------------------------------------------
BOWL_RIM = np.array([0.0, 0.047, 0.031])      # grasp point on the bowl's rim (+y side), from its origin
BOTTLE_NECK = np.array([0.0, 0.0, 0.142])     # the bottle's neck just under its top, from its origin (its bottom)


def bowl(ex):
    return ex.body("akita_black_bowl_1_main")


def bowl_to(ex, dest):
    """The bowl, by its rim, onto ``dest()`` (where its origin goes), let go 1 cm above."""
    yield from ex.pick(lambda: bowl(ex) + BOWL_RIM)
    yield from ex.place(lambda: dest() + BOWL_RIM + [0.0, 0.0, 0.01])


def bottle_to(ex, dest, clear: float):
    """The bottle, by the neck with the fingers along x (the hand's length then stays clear of the rack beside
    it), to ``dest()`` (where its bottom goes)."""
    ex.R = rot_z(np.pi / 2) @ DOWN
    yield from ex.pick(lambda: ex.body("wine_bottle_1_main") + BOTTLE_NECK)
    yield from ex.place(lambda: dest() + BOTTLE_NECK, clear=clear)


def goal_bowl_on_stove(ex):
    yield from bowl_to(ex, lambda: ex.site("flat_stove_1_cook_region") + [0.0, 0.0, 0.03])


def goal_bowl_on_cabinet(ex):
    yield from bowl_to(ex, lambda: ex.site("wooden_cabinet_1_top_side") + [-0.04, 0.02, 0.005])


def goal_bowl_on_plate(ex):
    yield from bowl_to(ex, lambda: ex.body("plate_1_main"))


def goal_cheese_in_bowl(ex):
    yield from ex.pick(lambda: ex.body("cream_cheese_1_main") + [0.0, 0.0, 0.004])
    yield from ex.place(lambda: bowl(ex) + [0.0, 0.0, 0.06])


def goal_bottle_on_cabinet(ex):
    yield from bottle_to(ex, lambda: ex.site("wooden_cabinet_1_top_side") + [-0.06, 0.04, 0.006], clear=0.03)


def goal_bottle_on_rack(ex):
    yield from bottle_to(ex, lambda: ex.site("wine_rack_1_top_region") + [0.06, -0.045, 0.06], clear=0.03)


# ---- drawers and knob -------------------------------------------------------------------------------
DRAWER = {"top": "wooden_cabinet_1_cabinet_top", "middle": "wooden_cabinet_1_cabinet_middle"}
HANDLE_Z = {"top": 0.184, "middle": 0.1104}   # the handle bar's height over the drawer's (= the cabinet's) origin


def open_drawer(ex, level: str, pull: float = 0.17, stop: float = -0.155):
    """Turn the hand sideways above the table, come down in front of the drawer's handle, clamp it, pull until
    the drawer's slide passes ``stop`` (it opens toward +y, the slide toward negative values)."""
    grasp = lambda: ex.body(DRAWER[level]) + [0.0029, 0.095, HANDLE_Z[level]]
    front = lambda: grasp() + [0.0, 0.06, 0.0]
    ex.R = SIDE
    yield from ex.goto(front, tol=0.01, via=[lambda: np.r_[front()[:2], max(front()[2], 1.08)]])
    yield from ex.goto(grasp, tol=0.005, speed=0.5)
    yield from ex.gripper(CLOSE)
    q = lambda: ex.env.state()[44 + ("top", "middle").index(level)]
    yield from ex.goto(grasp() + [0.0, pull, 0.0], tol=0.01, speed=0.6, until=lambda: q() < stop)


def goal_open_middle(ex):
    yield from open_drawer(ex, "middle")


def goal_bowl_in_top_drawer(ex):
    yield from open_drawer(ex, "top", pull=0.15, stop=-0.145)
    yield from ex.gripper(OPEN, 5)
    yield from ex.goto(ex.pos() + [0.0, 0.05, 0.06], tol=0.02)
    ex.R = DOWN
    rim = lambda: bowl(ex) + BOWL_RIM
    # beside the bowl, fingertips just over its rim, then in (the open drawer overhangs the bowl)
    yield from ex.goto(lambda: rim() + [0.0, 0.045, 0.034], tol=0.01, via=[lambda: rim() + [0.0, 0.045, 0.12]])
    yield from ex.goto(rim, tol=0.006, speed=0.5)
    yield from ex.gripper(CLOSE)
    # lift it off the table (the hand's top stays under the drawer), out until its rim is 2 cm clear of the
    # drawer's front, then up
    p = ex.pos() + [0.0, 0.0, 0.015]
    yield from ex.goto(p, tol=0.005, speed=0.5)
    clear_y = ex.body(DRAWER["top"])[1] + 0.078 + 0.02 + 0.053 + BOWL_RIM[1]
    yield from ex.goto(np.r_[p[0], max(p[1] + 0.03, clear_y), p[2]], tol=0.015)

    def spot():       # midway between the top board's edge and the drawer's front, on the drawer's floor
        cab, drawer = ex.body("wooden_cabinet_1_main"), ex.body(DRAWER["top"])
        y = 0.5 * ((cab[1] + 0.0784) + (drawer[1] + 0.0726))
        return np.array([cab[0] - 0.003, y, cab[2] + 0.1592]) + BOWL_RIM + [0.0, 0.0, 0.01]

    yield from ex.place(spot, clear=0.09)


def goal_turn_on_stove(ex):
    """Grasp the knob's bar (along x at 0 rad) over its axis and turn the wrist counter-clockwise, 0.4 rad ahead
    of the knob, until LIBERO's 0.5 rad (the env then ends the episode)."""
    knob = lambda: ex.body("flat_stove_1_button") + [0.0, 0.0014, 0.032]
    yield from ex.goto(lambda: knob() + [0.0, 0.0, 0.07], tol=0.015)
    yield from ex.goto(knob, tol=0.005, speed=0.5)
    yield from ex.gripper(CLOSE)
    for _ in range(60):
        ex.R = rot_z(float(ex.env.state()[47]) + 0.4) @ DOWN
        yield ex.action(knob(), 0.5)


# ---- pushing ----------------------------------------------------------------------------------------
PLATE_R = 0.075      # plate centre to the closed fingers' centre when they touch its rim
PUSH_TILT = 0.5      # rad: the hand leans forward over the plate (the cabinet's handles are right behind it)


def push_frame(d: np.ndarray, tilt: float) -> np.ndarray:
    """Grip-site orientation for pushing along the horizontal unit vector ``d``: fingers across the push,
    pointing down and back by ``tilt`` (the hand leans ahead of the fingertips)."""
    f = np.array([-d[1], d[0], 0.0])
    a = np.array([-d[0] * np.sin(tilt), -d[1] * np.sin(tilt), -np.cos(tilt)])
    return np.stack([f, np.cross(a, f), a], axis=1)


def push(ex, body: str, goal, tol: float = 0.01, z: float = 0.915, gap: float = 0.012, slide=(0.0, 0.0)):
    """Closed fingers down just behind ``body`` (seen from ``goal()``, an xy point; the first time coming down
    ``slide`` away from there and sliding in low), push it there re-aiming every step (the fingers slide round
    its rim as it drifts), lift off. Where the fingers end up on the plate (it rode over them), lift off and
    start again from behind it (twice at most)."""
    obj = lambda: ex.body(body)[:2]
    done = lambda: np.linalg.norm(goal() - obj()) < tol
    ex.grip = CLOSE
    for attempt in range(3):
        ex.R = push_frame(unit(goal() - obj()), PUSH_TILT)
        start = lambda: np.r_[obj() - unit(goal() - obj()) * (PLATE_R + gap), z]
        side = np.r_[slide, 0.0] if attempt == 0 else np.zeros(3)
        yield from ex.goto(lambda: start() + side + [0.0, 0.0, 0.06], tol=0.02)
        if np.any(side):
            yield from ex.goto(lambda: start() + side, tol=0.01, speed=0.6)
        yield from ex.goto(start, tol=0.008, speed=0.6)

        def push_point():
            p, g = obj(), goal()
            d = unit(g - p)
            ex.R = push_frame(d, PUSH_TILT)
            return np.r_[p - d * PLATE_R + d * min(0.03, float(np.linalg.norm(g - p))), z]

        on_top = lambda: np.linalg.norm(ex.pos()[:2] - obj()) < PLATE_R - 0.025
        yield from ex.goto(push_point, tol=0.0, speed=0.6, timeout=100, until=lambda: done() or on_top())
        yield from ex.goto(ex.pos() + [0.0, 0.0, 0.05], tol=0.02)
        if done():
            return


def goal_push_plate(ex):
    goal = ex.site("main_table_stove_front_region")[:2]
    x0, y0 = ex.body("plate_1_main")[:2]

    def aim():        # straight ahead (+y) at first, turning onto the goal between 5 and 15 cm
        k = float(np.clip((ex.body("plate_1_main")[1] - y0 - 0.05) / 0.1, 0.0, 1.0))
        return np.array([x0 + k * (goal[0] - x0), goal[1]])

    yield from push(ex, "plate_1_main", aim, tol=0.01, slide=(-0.1, 0.0))


PLANS = {0: goal_open_middle, 1: goal_bowl_on_stove, 2: goal_bottle_on_cabinet, 3: goal_bowl_in_top_drawer,
         4: goal_bowl_on_cabinet, 5: goal_push_plate, 6: goal_cheese_in_bowl, 7: goal_turn_on_stove,
         8: goal_bowl_on_plate, 9: goal_bottle_on_rack}
