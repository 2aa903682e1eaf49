"""A scripted Franka Kitchen expert: task-space waypoints around each object's handle/knob site, turned into the
env's joint-velocity actions by damped least squares on mujoco's site Jacobian.

Each task is a short script of targets for the ``end_effector`` site (between the finger pads, near their base)
and the hand's orientation, read from the live simulator (handle, knob and kettle sites move with their
objects), plus gripper open/close commands:

- bottom / top burner: grasp the knob's bar from the front, turn the wrist about the knob's axis to the goal angle;
- light switch: closed fingers beside the lever's tip, sweep it to the left;
- slide cabinet: grasp the handle from the front-right, slide the door to the right;
- hinge cabinet (right door), microwave: grasp the handle from the front and follow the door's arc about its
  hinge, keeping the hand's orientation (the pull then comes onto a finger's face as the door opens); early on
  the handle may creep out along the fingers, and is grasped again where it is;
- kettle: grasp the handle from above (hand tilted forward, clear of the hood), lift, carry to the top-left
  burner, put down.

Redundancy: the Cartesian controller's joint path depends on where the arm starts, so each task's approach
first moves in joint space to the configuration in which that task's pre-grasp pose is reached from the initial
posture (``pregrasp_configs``, simulated once per process); every contact phase then runs as it does from a
fresh reset, whatever came before. Between tasks the hand backs off along its approach axis and, where a
joint-space move would sweep it through something an earlier task left open (the hinge-cabinet door, the
microwave door) or the knobs, kettle, passes through Cartesian via points first.

The hand's moves (damped least squares on the site Jacobian, null-space posture, gravity feed-forward) are
:class:`dynamo.envs.experts.kitchen_control.ArmController`, which the expert extends with the task scripts.
The expert reads the simulator (``env.model`` / ``env.data``): it is an oracle, not a learned policy.
Measured (docs/results/kitchen): all 4 planned tasks on 100/100 fresh seeds (2000-2099) and on the 160
development seeds (0-59, 100-199), with every planned task still done in the final state of those 160.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dynamo.envs.experts.kitchen_control import (CLOSE, OPEN, ArmController, ExpertConfig, hand_frame, rot_y, rot_z,
                                                  rotvec)
from dynamo.errors import DynamoError













class KitchenExpert(ArmController):
    """``reset(tasks=None)`` (default: the env's planned tasks), then ``act(obs) -> (9,) action`` each step."""

    def __init__(self, env, cfg: ExpertConfig | None = None, record_pre: bool = True):
        self.env = env
        self.cfg = cfg or ExpertConfig()
        m = env.model
        self.m, self.d = m, env.data
        self.sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self.kp = m.actuator_gainprm[:7, 0].copy()
        self._site = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in (
            "knob2_site", "knob4_site", "light_site", "slide_site", "hinge_site2", "microhandle_site", "kettle_site")}
        self._body = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in (
            "hingerightdoor", "microdoorroot", "kettle")}
        self._jnt = {n: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in (
            "right_hinge_cabinet", "microwave")}
        self.plan = None
        self.tasks: tuple[str, ...] = ()
        self.phase = ""
        self.stage = ""
        self.q_null = None
        self.cartesian_approach = False
        self.recording: dict | None = None      # set while pregrasp_configs() records
        self.q_pre = pregrasp_configs(type(env), self.cfg) if record_pre else {}

    # ---- public API ------------------------------------------------------------------------------
    def reset(self, tasks=None):
        self.tasks = tuple(tasks) if tasks is not None else tuple(self.env.tasks)
        for t in self.tasks:
            if t not in SCRIPTS:
                raise DynamoError(f"kitchen expert: no script for task {t!r}")
        self.grip = OPEN
        self.q_null = None
        self.phase = self.stage = ""
        self.plan = self._plan()

    def act(self, obs=None) -> np.ndarray:
        if self.plan is None:
            self.reset()
        try:
            cmd = next(self.plan)
        except StopIteration:
            cmd = None
        if cmd is None:                       # done: hold still
            cmd = (self.pos().copy(), self.rot().copy(), self.grip, self.cfg.slow)
            self.plan = iter(())
        if isinstance(cmd[0], str):            # ("joints", q target, grip)
            _, q, grip = cmd
            self.grip = grip
            return self._joint_action(q, grip)
        p, R, grip, speed = cmd
        self.grip = grip
        return self._action(p, R, grip, speed)

    # ---- state helpers ---------------------------------------------------------------------------





    # ---- control ---------------------------------------------------------------------------------



    def approach(self, task, p, R, grip, tol=0.01, rtol=0.05):
        """Go to a task's pre-grasp pose: first in joint space to the arm configuration in which the Cartesian
        controller reaches that pose from the initial posture (``pregrasp_configs``; so every task's contact
        phase starts from the same configuration, whatever was done before), then Cartesian."""
        if self.recording is None and not self.cartesian_approach:
            yield from self.joint_move(self.q_pre[task], grip)
        if self.recording is None:                           # the recorded pose itself stays exact
            self.q_null = self.q_pre[task]
            tol, rtol = tol * self.cfg.handover, rtol * self.cfg.handover
        yield from self.goto(p, R, grip, tol=tol, rtol=rtol, max_steps=40 if self.recording is None else 120,
                             stall=self.recording is None)
        self.q_null = None
        if self.recording is not None and self._reached(p, R, tol, rtol):
            self.recording[task] = self.d.qpos[:7].copy()


    # ---- script building blocks (generators of (pos, R, grip, speed)) ------------------------------



    def retreat(self):
        c = self.cfg
        R = self.rot().copy()
        p = self.pos() - R[:, 2] * c.retreat
        yield from self.hold(self.pos().copy(), R, OPEN, c.open_steps)
        yield from self.goto(p, R, OPEN, c.slow, tol=0.03, rtol=0.3, max_steps=12)

    def _plan(self):
        for i, t in enumerate(self.tasks):
            self.phase = t
            self.cartesian_approach = False
            if i:
                vias = self._vias(self.tasks[i - 1], t)
                for p in vias:                               # around what earlier tasks left open
                    yield from self.goto(np.asarray(p), self.rot().copy(), OPEN, tol=0.04, rtol=0.5, max_steps=25)
                # coming in from the right of an open hinge door: a joint-space move could swing through it
                self.cartesian_approach = bool(vias) and vias[-1] == FRONT_RIGHT
            yield from SCRIPTS[t](self)
            yield from self.retreat()
        self.phase = "done"

    def _vias(self, prev: str, nxt: str) -> list:
        """Cartesian via points between two tasks, before the joint-space move to the next pre-grasp posture
        (which would otherwise sweep the hand through an open microwave or hinge-cabinet door, or the kettle)."""
        pts = []
        if prev == "microwave":
            pts.append(MICROWAVE_EXIT)
        elif prev == "kettle":
            pts.append(KETTLE_EXIT)
        elif prev in ("bottom burner", "top burner", "light switch"):   # back off from the knob panel
            pts.append((float(self.pos()[0]), PANEL_BACKOFF_Y, float(self.pos()[2])))
        if self.qpos("right_hinge_cabinet") > 0.3:            # the open hinge door splits the upper workspace
            right_prev, right_next = prev in ("slide cabinet", "hinge cabinet"), nxt == "slide cabinet"
            if prev == "hinge cabinet":
                pts.append(FRONT_RIGHT if right_next else FRONT_LEFT)
            elif right_prev and not right_next:
                pts += [FRONT_RIGHT, FRONT_LEFT]
            elif right_next and not right_prev:
                pts += [FRONT_LEFT, FRONT_RIGHT]
        return pts

    def dist(self, task: str) -> float:
        """The task's distance to its goal (completed below BONUS_THRESH = 0.3)."""
        return float(np.linalg.norm(self.d.qpos[self.env.task_indices[task]] - self.env.task_goals[task]))

    # ---- tasks -----------------------------------------------------------------------------------
    def knob(self, task: str, site: str):
        """Grasp the knob's bar from the front (fingers either side), turn the wrist about the knob's axis."""
        c = self.cfg
        R0 = hand_frame((0, 1, 0), (1, 0, 0))
        k = self.site(site) + np.array([0.0, -0.03, 0.0])   # pads over the bar, tips off the base plate
        yield from self.approach(task, k + np.array([0, -c.pre, 0]), R0, OPEN)
        yield from self.reach(k, R0, OPEN, c.slow)
        yield from self.grasp(k, R0, c.close_steps)
        th = 0.0
        goal = float(self.env.task_goals[task][0])              # the knob's goal angle (D4RL)
        for _ in range(30):                                   # stop at the goal angle (the wrist lags ~0.05 rad)
            if self.d.qpos[self.env.task_indices[task][0]] < goal + 0.06:
                break
            th = min(th + c.knob_rate, 1.4)
            yield (k, rot_y(th) @ R0, CLOSE, c.slow)

    def light(self):
        """Closed fingers beside the switch lever's tip, sweep it to the left."""
        c = self.cfg
        R0 = hand_frame((0, 1, 0), (1, 0, 0))
        tip = self.site("light_site")
        start = tip + np.array([0.06, 0.0, 0.0])
        yield from self.approach("light switch", start + np.array([0, -c.pre, 0]), R0, CLOSE)
        yield from self.reach(start, R0, CLOSE, c.slow)
        end = tip + np.array([-0.07, 0.0, 0.0])
        for _ in range(30):
            if self.dist("light switch") < 0.05:
                break
            yield (end, R0, CLOSE, c.slow)

    def slide(self, yaw: float = 0.6):
        """Grasp the handle from the front-right (the hand turned ``yaw`` rad to the left, so that it stays clear
        of an open hinge-cabinet door on the handle's left), slide the door to the right."""
        c = self.cfg
        R0 = rot_z(yaw) @ hand_frame((0, 1, 0), (1, 0, 0))
        if self.cartesian_approach:      # no joint-space move first: of the two equivalent grasps (fingers
            R1 = R0 @ rot_z(np.pi)         # swapped), take the one nearer the hand's orientation (wrist limits)
            if np.linalg.norm(rotvec(R1 @ self.rot().T)) < np.linalg.norm(rotvec(R0 @ self.rot().T)):
                R0 = R1
        h = self.site("slide_site")
        yield from self.approach("slide cabinet", h - c.pre * R0[:, 2], R0, OPEN)
        for _ in range(3):                                    # grasp; again if the fingers closed on nothing
            yield from self.reach(h, R0, OPEN, c.slow, max_steps=25)
            yield from self.grasp(h, R0, c.close_steps)
            if self.fingers() > 0.02:
                break
            yield from self.gripper(OPEN, c.open_steps)
            yield from self.goto(h - 0.06 * R0[:, 2], R0, OPEN, c.slow, tol=0.02, max_steps=10)
        end = h + np.array([0.3, 0, 0])
        for _ in range(40):
            if self.dist("slide cabinet") < c.margin:
                break
            yield (end, R0, CLOSE, c.slow)

    def door(self, task: str, site: str, body: str, joint: str, sign: float, target: float, flip: bool = False):
        """Grasp a vertical handle from the front and open its door along the arc about the hinge (the door
        body's origin, joint axis = world z), the hand keeping its initial orientation (the handle is a
        cylinder, so it turns freely between the fingers; as the door opens, the pull comes onto a finger's face
        instead of along the fingers). Early on the pull runs along the fingers and the handle can creep out:
        when it has slid ``slip`` m toward the fingertips, let go and grasp again where it is."""
        c = self.cfg
        hinge = self.d.xpos[self._body[body]].copy()
        th0 = self.qpos(joint)
        Rdoor = self.d.xmat[self._body[body]].reshape(3, 3).copy()
        R0 = hand_frame(Rdoor[:, 1], -Rdoor[:, 0] if flip else Rdoor[:, 0])   # door body's +y points into the cabinet
        a0 = R0[:, 2]
        h = self.site(site)
        r0 = h - hinge
        yield from self.approach(task, h - c.pre * a0, R0, OPEN)
        for _ in range(6):                                     # grasp, pull, re-grasp after a slip
            h = self.site(site)
            yield from self.reach(h, R0, OPEN, c.slow, tol=0.008)
            yield from self.grasp(h, R0, c.close_steps)
            th = self.qpos(joint) - th0
            for _ in range(60):
                if self.dist(task) < c.margin:
                    break
                cur = self.qpos(joint) - th0
                rel = R0.T @ (self.site(site) - self.pos())    # handle in the hand's frame
                if rel[2] > c.slip or np.linalg.norm(rel) > 0.03:
                    break
                th = sign * min(sign * th + c.door_rate, sign * cur + c.door_lead, target)
                yield (hinge + rot_z(th) @ r0, R0, CLOSE, c.slow)
            if self.dist(task) < c.margin:
                break
            yield from self.gripper(OPEN, c.open_steps)

    def kettle(self, tilt: float = 0.8):
        """Grasp the handle (a bar along x) from above, the hand tilted ``tilt`` rad forward (so that the wrist
        stays clear of the hood and its knobs at the back burner), lift, carry to the top-left burner, put down."""
        c = self.cfg
        a = np.array([0.0, np.sin(tilt), -np.cos(tilt)])
        R0 = hand_frame(a, (0.0, np.cos(tilt), np.sin(tilt)))
        h = self.site("kettle_site")
        yield from self.approach("kettle", h - c.pre * a, R0, OPEN, tol=0.005, rtol=0.03)
        yield from self.reach(h, R0, OPEN, c.slow, tol=0.008)
        yield from self.grasp(h, R0, c.close_steps + 1)
        off = h - self.d.xpos[self._body["kettle"]]
        yield from self.goto(h + np.array([0, 0, 0.05]), R0, CLOSE, c.slow, tol=0.02, max_steps=10)
        goal = np.array([-0.23, 0.75, 1.62]) + off
        yield from self.goto(goal + np.array([0, 0, 0.05]), R0, CLOSE, c.carry, tol=0.02, max_steps=40)
        yield from self.goto(goal + np.array([0, 0, 0.01]), R0, CLOSE, c.slow, tol=0.01, max_steps=10)


_PRE: dict[tuple, dict] = {}


def pregrasp_configs(env_class, cfg: ExpertConfig | None = None) -> dict[str, np.ndarray]:
    """Arm configuration at each task's pre-grasp pose, as reached by the Cartesian controller from the
    initial posture (no reset noise), in a private env of ``env_class`` (the expert's env's class: this module
    imports nothing from dynamo.envs.kitchen): simulated once per process (~0.5 s) and cached."""
    cfg = cfg or ExpertConfig()
    key = (env_class.__qualname__, *sorted(vars(cfg).items()))
    if key not in _PRE:
        env = env_class(image_size=8, render=False, init_noise=0.0)
        ex = KitchenExpert(env, cfg, record_pre=False)
        out: dict[str, np.ndarray] = {}
        for task in SCRIPTS:
            env.reset(seed=0, options={"tasks": (task,)})
            ex.reset()
            ex.recording = out
            for _ in range(130):
                if task in out:
                    break
                env.step(ex.act())
        env.close()
        missing = [t for t in SCRIPTS if t not in out]
        if missing:
            raise DynamoError(f"kitchen expert: pre-grasp pose not reached for {missing}")
        _PRE[key] = out
    return _PRE[key]


# via points (world, m): in front of an open hinge-cabinet door, right and left of it; above and right of an
# open microwave door; in front of the back burner
FRONT_RIGHT = (0.0, 0.28, 2.42)
FRONT_LEFT = (-0.3, 0.2, 2.3)
MICROWAVE_EXIT = (-0.55, 0.08, 2.1)
KETTLE_EXIT = (-0.23, 0.42, 1.97)         # back out from under the hood, below the knobs
PANEL_BACKOFF_Y = 0.40                    # after a knob or the light switch: back off to this y first

SCRIPTS = {
    "bottom burner": lambda ex: ex.knob("bottom burner", "knob2_site"),
    "top burner": lambda ex: ex.knob("top burner", "knob4_site"),
    "light switch": lambda ex: ex.light(),
    "slide cabinet": lambda ex: ex.slide(),
    "hinge cabinet": lambda ex: ex.door("hinge cabinet", "hinge_site2", "hingerightdoor", "right_hinge_cabinet",
                                        1.0, 1.4),
    "microwave": lambda ex: ex.door("microwave", "microhandle_site", "microdoorroot", "microwave", -1.0, 0.8,
                                    flip=True),
    "kettle": lambda ex: ex.kettle(),
}
