"""Franka Kitchen (Gupta et al. 2019, the D4RL scene; DynaMo section 4.1) on plain ``mujoco``, dynamo's env contract.

The scene is gymnasium-robotics' ``FrankaKitchen-v1`` model (``kitchen_env_model.xml``, the D4RL kitchen ported
to the maintained ``mujoco`` bindings), loaded straight into ``mujoco`` -- gymnasium-robotics is only the
source of the XML and meshes, its env classes are not used (1.4.2's fail on mujoco 3.17 / 4.x, whose joint-type
enums no longer compare equal to ints, and render through a 2560x1920 8x-MSAA buffer with 4096-px shadow maps:
~2 frames/s on 2 CPU cores).

Control is FrankaKitchen-v1's, i.e. D4RL's: an action in ``[-1, 1]^9`` is scaled by 2 to joint velocities
(7 arm joints in rad/s, then the 2 finger slides in m/s), the position actuators get the target
``q + velocity * dt`` (clipped to the robot's position bounds) and the physics runs 40 steps of 2 ms, so one env
step is 80 ms (12.5 Hz). Unlike gymnasium-robotics no noise is added to the joint readings (the control and the
state are exact); the reset puts the robot and objects at FrankaKitchen-v1's initial configuration with a small
seeded uniform offset (``init_noise`` rad, default 0.02) on the 7 arm joints, so resets are deterministic
from the seed.

Observation ``{"pixels": (1, H, W, 3) uint8, "state": (30,) float32}``; the state is ``qpos`` laid out as
``STATE_NAMES``::

    [ 0: 7] arm joints 1-7 (rad)                 [ 7: 9] finger slides (m, 0 = closed, 0.04 = open)
    [ 9:17] 4 x (knob angle, burner slide):      bottom-right, bottom-left, top-right, top-left burner
    [17:19] light switch angle, light joint      [19] slide-cabinet door (m)
    [20:22] hinge cabinet left, right door (rad) [22] microwave door (rad)
    [23:30] kettle free joint: x, y, z, qw, qx, qy, qz

Tasks (``TASKS``) and completion follow D4RL / FrankaKitchen-v1 exactly: task ``k`` is complete when the
Euclidean distance between ``qpos[OBS_ELEMENT_INDICES[k]]`` and ``OBS_ELEMENT_GOALS[k]`` is below
``BONUS_THRESH`` = 0.3; a task counts as completed from the first step it is (as D4RL removes completed tasks).
All seven tasks are watched; ``info["completed"]`` lists the names completed so far (in completion order),
``info["tasks_completed"]`` is their number, ``info["new_completions"]`` those of this step. Each episode also
has 4 planned tasks (``info["tasks"]``, ``tasks_for_seed(seed)``: a seeded draw of 4 of the 7 tasks and their
order), which the scripted expert performs and which define ``success``; the paper's metric (mean completed
tasks, at most 4) counts any of the seven, as in D4RL evaluation. The episode terminates when 4 tasks are
completed and is truncated at ``MAX_STEPS``.

Multi-task use (BAKU): an episode's *task* is its planned order, named ``"microwave, kettle, bottom burner, light
switch"`` (:func:`task_name`; the instruction reads "microwave, then kettle, ...", :func:`task_instruction`).
``dynamo collect kitchen`` stores it per episode (meta/episode_tasks into the attrs ``task_names``, the orders the
store holds in order of first appearance: see :func:`expert_episode`); a task-conditioned policy is evaluated on the
orders it was trained on, episode i on its task i % n, reset with ``options={"tasks": order}``
(:func:`task_reset_options`), and the report adds each task's numbers (``per_task``, dynamo.eval.rollout).

Pixels are rendered offscreen with mujoco's own renderer from FrankaKitchen-v1's default free camera, with
shadows, reflections, skybox and multisampling off (shadows alone cost ~10x on a software GL), and the arm
drawn with its collision meshes (``light_arm``, 2.3k instead of 130k triangles: ~2.5x faster frames, nearly the
same look; the fingers keep their visual mesh). ``MUJOCO_GL`` defaults to ``egl`` (set here before mujoco is
imported; set it yourself to override): it works headless with mesa's EGL + llvmpipe (libegl1, libgl1-mesa-dri)
and, unlike ``osmesa``, needs no extra package (libosmesa6); the two measured the same speed. If mujoco was
imported before this module without ``MUJOCO_GL`` and there is no display, the EGL context is swapped in.
``render=False`` gives all-zero pixels (state-only rollouts).

Collection settings (``dynamo collect kitchen --set KEY=VALUE``, ``COLLECT_OPTIONS``): ``orders=k`` plans every
demo from the fixed pool of k orders of :func:`order_pool` instead of one of all 840; ``action_noise=s`` executes
the expert's action plus seeded Gaussian noise of std s (the env adds it in ``step``) while the store records the
clean command, so that the closed-loop expert's demos show recoveries from small perturbations (DART, Laskey et
al. 2017); ``handover=h`` (> 1) makes the expert's moves hand over to the next at h x their tolerance, and its
grasps close while the hand still converges onto the handle, so no demo stands still where one move ends and the
next begins (``ExpertConfig.handover``). All are kept in the store's attrs ``env_options``.

Measured on 2 CPU cores (benchmarks/kitchen_env.py, docs/results/kitchen): ~410 env steps/s without
rendering, ~80 with one 64-128 px view, ~62 at 224 px; the scripted expert completes its 4 planned tasks on
100/100 fresh seeds (mean 253 steps, max 331 of ``MAX_STEPS`` = 400), a uniform random policy 0.05 tasks.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import importlib.util
import os
import sys
import weakref
from pathlib import Path
from typing import ClassVar

from dynamo.envs import gl

_MUJOCO_EARLY = "mujoco" in sys.modules        # imported before us: its GL backend is already fixed
_GL_CHOSEN = gl.prepare()                      # MUJOCO_GL=egl unless the user chose; triton before mesa's LLVM

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dynamo.envs.episode import demonstration, run_episode
from dynamo.errors import DynamoError

try:
    import mujoco  # imported after MUJOCO_GL is set
except ImportError as e:  # pragma: no cover - exercised only without the extra
    raise ImportError(f"mujoco ({e})") from None
if importlib.util.find_spec("gymnasium_robotics") is None:  # pragma: no cover - only without the extra
    raise ImportError("gymnasium-robotics (it ships the Franka Kitchen model)")
if _MUJOCO_EARLY and not _GL_CHOSEN and not os.environ.get("DISPLAY"):  # pragma: no cover
    # mujoco was imported without MUJOCO_GL, so it picked GLFW, which needs a display: render with EGL instead
    with contextlib.suppress(Exception):
        from mujoco import egl as _egl
        from mujoco import gl_context as _gl_context

        _gl_context.GLContext = _egl.GLContext

TASKS = ("microwave", "kettle", "bottom burner", "top burner", "light switch", "slide cabinet", "hinge cabinet")
# D4RL / gymnasium-robotics FrankaKitchen-v1 (kitchen_env.py): qpos indices and goal values of each task
OBS_ELEMENT_INDICES = {
    "bottom burner": np.array([11, 12]),
    "top burner": np.array([15, 16]),
    "light switch": np.array([17, 18]),
    "slide cabinet": np.array([19]),
    "hinge cabinet": np.array([20, 21]),
    "microwave": np.array([22]),
    "kettle": np.array([23, 24, 25, 26, 27, 28, 29]),
}
OBS_ELEMENT_GOALS = {
    "bottom burner": np.array([-0.88, -0.01]),
    "top burner": np.array([-0.92, -0.01]),
    "light switch": np.array([-0.69, -0.05]),
    "slide cabinet": np.array([0.37]),
    "hinge cabinet": np.array([0.0, 1.45]),
    "microwave": np.array([-0.75]),
    "kettle": np.array([-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06]),
}
BONUS_THRESH = 0.3
N_EPISODE_TASKS = 4
MAX_STEPS = 400
TERMINAL_ACTION = "zero"   # demonstrations keep the terminal observation, with a zero velocity (dynamo.envs.episode)

STATE_NAMES = [
    *(f"arm_joint{i}" for i in range(1, 8)), "finger_left", "finger_right",
    "knob_bottom_right", "burner_bottom_right", "knob_bottom_left", "burner_bottom_left",
    "knob_top_right", "burner_top_right", "knob_top_left", "burner_top_left",
    "light_switch", "light_joint", "slide_cabinet", "hinge_cabinet_left", "hinge_cabinet_right", "microwave",
    "kettle_x", "kettle_y", "kettle_z", "kettle_qw", "kettle_qx", "kettle_qy", "kettle_qz",
]
STATE_DIM = len(STATE_NAMES)  # 30

# FrankaKitchen-v1's initial configuration (KitchenEnv.__init__: robot_env.init_qpos), from D4RL
INIT_QPOS = np.array([
    1.48388023e-01, -1.76848573e00, 1.84390296e00, -2.47685760e00, 2.60252026e-01, 7.12533105e-01,
    1.59515394e00, 4.79267505e-02, 3.71350919e-02, -2.66279850e-04, -5.18043486e-05, 3.12877220e-05,
    -4.51199853e-05, -3.90842156e-06, -4.22629655e-05, 6.28065475e-05, 4.04984708e-05, 4.62730939e-04,
    -2.26906415e-04, -4.65501369e-04, -6.44129196e-03, -1.77048263e-03, 1.08009684e-03, -2.69397440e-01,
    3.50383255e-01, 1.61944683e00, 1.00618764e00, 4.06395120e-03, -6.62095997e-03, -2.68278933e-04,
])
# franka_config.xml: position bounds of the 9 robot joints (the velocity bounds, +-10, never bind: |2 a| <= 2)
POS_BOUNDS = np.array([[-2.9, 2.9], [-1.8, 1.8], [-2.9, 2.9], [-3.1, 0.0], [-2.9, 2.9], [0.0, 3.8], [-2.9, 2.9],
                       [0.0, 0.04], [0.0, 0.04]])
ACTION_SCALE = 2.0          # FrankaKitchen-v1: act_mid 0, act_rng 2
FRAME_SKIP = 40             # x 2 ms = 80 ms per env step
# FrankaKitchen-v1's default free camera (franka_env.DEFAULT_CAMERA_CONFIG)
CAMERA = {"distance": 2.2, "azimuth": 70.0, "elevation": -35.0, "lookat": (-0.2, 0.5, 2.0)}
ARM_RGBA = (0.95, 0.99, 0.92, 1.0)   # the visual meshes' colour (assets.xml, class panda_viz)


def model_path() -> Path:
    """kitchen_env_model.xml inside the installed gymnasium-robotics (found without importing the package)."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("gymnasium_robotics (the Franka Kitchen model)")
    root = Path(next(iter(spec.submodule_search_locations)))
    p = root / "envs" / "assets" / "kitchen_franka" / "kitchen_assets" / "kitchen_env_model.xml"
    if not p.exists():
        raise DynamoError(f"{p}: missing (gymnasium-robotics without the Franka Kitchen assets; "
                          "pip install gymnasium-robotics==1.4.2)")
    return p


_MODEL_CACHE: dict[str, mujoco.MjModel] = {}
_LIVE_ENVS: weakref.WeakSet = weakref.WeakSet()


def _close_all() -> None:
    """Free GL contexts at exit before mujoco's own EGL/OSMesa teardown (registered after it, so run before it;
    a context freed after that teardown raises in ``__del__``)."""
    for env in list(_LIVE_ENVS):
        env.close()


def load_model() -> mujoco.MjModel:
    """A fresh copy of the compiled kitchen model (compiling the XML takes ~0.3 s, so it is done once)."""
    key = str(model_path())
    if key not in _MODEL_CACHE:
        _MODEL_CACHE[key] = mujoco.MjModel.from_xml_path(key)
    return _copy_model(_MODEL_CACHE[key])


def _copy_model(m):
    import copy

    return copy.deepcopy(m)


def _draw_arm_with_collision_meshes(m) -> None:
    """Draw the Franka's links with their convex collision meshes (2.3k triangles) instead of the visual ones
    (130k): a frame renders ~2.5x faster on a software GL, the arm looks nearly the same. Fingers keep their
    visual mesh. Rendering only -- collision geoms keep their contact settings."""
    for g in range(m.ngeom):
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_MESH:
            continue
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_MESH, m.geom_dataid[g]) or ""
        if name.endswith("_viz") and not name.startswith("finger"):
            m.geom_group[g] = 3                      # hidden (mujoco draws groups 0-2 by default)
        elif name.endswith("_col"):
            m.geom_group[g] = 0
            m.geom_rgba[g] = ARM_RGBA
            m.geom_matid[g] = -1


def task_distances(qpos: np.ndarray) -> dict[str, float]:
    """Distance of each task's object joints to its D4RL goal."""
    return {k: float(np.linalg.norm(qpos[OBS_ELEMENT_INDICES[k]] - OBS_ELEMENT_GOALS[k])) for k in TASKS}


def tasks_done(qpos: np.ndarray) -> list[str]:
    """The tasks whose goal is reached (distance < BONUS_THRESH) in this configuration, in TASKS order."""
    return [k for k, d in task_distances(qpos).items() if d < BONUS_THRESH]


N_ORDERS = 840                 # 7 * 6 * 5 * 4 ordered draws of 4 of the 7 tasks
ORDER_POOL_SEED = 566          # the generator of order_pool's fixed list


def tasks_for_seed(seed: int | None, rng: np.random.Generator | None = None,
                   orders: int | None = None) -> tuple[str, ...]:
    """The episode's 4 planned tasks, in order: a draw of 4 of the 7 tasks (a random permutation) from a
    generator seeded by ``seed`` (independent of the reset noise's), or from ``rng`` when seed is None.
    ``orders`` = k: instead one of the k orders of :func:`order_pool` (uniformly), from the same generator."""
    if seed is not None:
        rng = np.random.default_rng([int(seed), 7])
    elif rng is None:
        rng = np.random.default_rng()
    if orders is not None:
        pool = order_pool(orders)
        return pool[int(rng.integers(len(pool)))]
    order = rng.permutation(len(TASKS))[:N_EPISODE_TASKS]
    return tuple(TASKS[i] for i in order)


def order_pool(k: int) -> tuple[tuple[str, ...], ...]:
    """A fixed list of ``k`` distinct task orders (1 <= k <= 840), each pool the first k of the next: what a store
    collected with ``dynamo collect kitchen --set orders=k`` plans its demonstrations from. Human demonstration sets
    repeat a few orders (the paper's 566 kitchen demos: a public LeRobot copy lists 8 tasks), where the expert's
    default draw (one of 840 per episode) gives about one demo per order."""
    from dynamo.settings import check_value

    return _order_pool(check_value("orders", k, int, f"[1, {N_ORDERS}]", where="kitchen"))


@functools.lru_cache(maxsize=8)
def _order_pool(k: int) -> tuple[tuple[str, ...], ...]:   # cached: every reset of an orders=k env draws from it
    rng = np.random.default_rng(ORDER_POOL_SEED)
    pool: dict[tuple[str, ...], None] = {}
    while len(pool) < k:
        pool.setdefault(tuple(TASKS[i] for i in rng.permutation(len(TASKS))[:N_EPISODE_TASKS]))
    return tuple(pool)


# ---- an episode's task, for multi-task stores and task-conditioned policies --------------------------------------
def task_name(order) -> str:
    """The name of a task order, the planned tasks joined by ", " (e.g. "microwave, kettle, bottom burner, light
    switch"): what a collected store's ``task_names`` list and a task-conditioned policy is told."""
    return ", ".join(order)


def task_instruction(order) -> str:
    """The order as an instruction, "microwave, then kettle, then bottom burner, then light switch" (the store's
    ``task_instructions``: what a sentence encoder embeds for BAKU's ``task_encoder``)."""
    return ", then ".join(order)


def task_order(task) -> tuple[str, ...]:
    """A task order given by its name (:func:`task_name`) or instruction (:func:`task_instruction`; case and
    spacing ignored) -> the tuple of its 4 planned tasks; anything else is a DynamoError naming it."""
    parts = [" ".join(p.split()) for p in str(task).lower().replace("_", " ").rstrip(". ").split(",")]
    order = tuple(p[5:] if p.startswith("then ") else p for p in parts)
    if (not isinstance(task, str) or len(order) != N_EPISODE_TASKS or len(set(order)) != N_EPISODE_TASKS
            or not set(order) <= set(TASKS)):
        raise DynamoError(f"kitchen: task {task!r} is not a kitchen task order ({N_EPISODE_TASKS} distinct tasks of "
                          f"{', '.join(TASKS)}, joined by ', ', e.g. {task_name(TASKS[:N_EPISODE_TASKS])!r})")
    return order


class KitchenEnv(gym.Env):
    """The D4RL Franka kitchen with dict observations, seven watched tasks and 4 planned ones per episode."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 12.5}
    task_indices: ClassVar[dict] = OBS_ELEMENT_INDICES    # the expert reads the D4RL task definitions off the env
    task_goals: ClassVar[dict] = OBS_ELEMENT_GOALS

    def __init__(self, image_size: int = 96, seed: int | None = None, max_steps: int = MAX_STEPS,
                 render: bool = True, init_noise: float = 0.02, tasks: tuple[str, ...] | None = None,
                 camera: dict | None = None, light_arm: bool = True, orders: int | None = None,
                 action_noise: float = 0.0):
        if int(image_size) <= 0:
            raise DynamoError(f"kitchen: image size must be positive, got {image_size}")
        gl.check_size(image_size, "kitchen")
        if tasks is not None:
            bad = [t for t in tasks if t not in TASKS]
            if bad:
                raise DynamoError(f"kitchen: unknown task(s) {bad}; known: {', '.join(TASKS)}")
        self.image_size = int(image_size)
        self.max_steps = int(max_steps)
        self.render_pixels = bool(render)
        self.init_noise = float(init_noise)
        self.fixed_tasks = tuple(tasks) if tasks is not None else None
        if orders is not None:
            order_pool(orders)                          # checks it: a DynamoError naming the value
        self.orders = None if orders is None else int(orders)   # plan each episode from order_pool(orders)
        if not (isinstance(action_noise, (int, float)) and 0.0 <= float(action_noise) <= 1.0):
            raise DynamoError(f"kitchen: action_noise={action_noise!r} is not a noise std in [0, 1]")
        self.action_noise = float(action_noise)     # DART-style: executed = commanded + N(0, noise^2), per episode
        self._noise_rng = np.random.default_rng([0 if seed is None else int(seed), 11])
        self.render_mode = "rgb_array"
        self.model = load_model()
        if light_arm:
            _draw_arm_with_collision_meshes(self.model)
        self.data = mujoco.MjData(self.model)
        self.dt = self.model.opt.timestep * FRAME_SKIP
        S = self.image_size
        self.observation_space = spaces.Dict({
            "pixels": spaces.Box(0, 255, (1, S, S, 3), np.uint8),
            "state": spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32),
        })
        self.action_space = spaces.Box(-1.0, 1.0, (9,), np.float32)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam = {**CAMERA, **(camera or {})}
        self._cam.distance, self._cam.azimuth, self._cam.elevation = cam["distance"], cam["azimuth"], cam["elevation"]
        self._cam.lookat[:] = cam["lookat"]
        self._renderer = None
        self._rng = np.random.default_rng(seed)
        self._default_seed = seed
        self.episode_seed: int | None = None
        self.tasks: tuple[str, ...] = self.fixed_tasks or tasks_for_seed(seed, self._rng, self.orders)
        self.completed: list[str] = []
        self.t = 0
        self._reset_sim(np.zeros(7))

    # ---- gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is None and self.episode_seed is None:
            seed = self._default_seed
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(int(seed))
        self.episode_seed = seed
        if seed is not None:
            self._noise_rng = np.random.default_rng([int(seed), 11])
        options = options or {}
        if "tasks" in options:
            tasks = tuple(options["tasks"])
        elif self.fixed_tasks is not None:
            tasks = self.fixed_tasks
        else:
            tasks = tasks_for_seed(seed, self._rng, self.orders)
        bad = [t for t in tasks if t not in TASKS]
        if bad:
            raise DynamoError(f"kitchen: unknown task(s) {bad}; known: {', '.join(TASKS)}")
        self.tasks = tasks
        self._reset_sim(self._rng.uniform(-self.init_noise, self.init_noise, 7))
        self.completed = []
        self.t = 0
        return self.observation(), self._info([])

    def _reset_sim(self, arm_offset: np.ndarray) -> None:
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = INIT_QPOS
        d.qpos[:7] += arm_offset
        d.qvel[:] = 0.0
        d.ctrl[:] = d.qpos[:9]
        mujoco.mj_forward(m, d)

    def step(self, action):
        a = np.asarray(action, dtype=np.float64).reshape(9)
        if self.action_noise > 0:            # the recorded action stays the commanded one: the demos show recoveries
            a = a + self._noise_rng.normal(0.0, self.action_noise, 9)
        a = np.clip(a, -1.0, 1.0)
        d = self.data
        target = d.qpos[:9] + ACTION_SCALE * a * self.dt
        d.ctrl[:] = np.clip(target, POS_BOUNDS[:, 0], POS_BOUNDS[:, 1])
        mujoco.mj_step(self.model, d, nstep=FRAME_SKIP)
        self.t += 1
        new = [k for k in tasks_done(d.qpos) if k not in self.completed]
        self.completed.extend(new)
        info = self._info(new)
        terminated = len(self.completed) >= N_EPISODE_TASKS
        truncated = (not terminated) and self.t >= self.max_steps
        return self.observation(), float(len(new)), bool(terminated), bool(truncated), info

    def _info(self, new: list[str]) -> dict:
        planned = [k for k in self.tasks if k in self.completed]
        return {
            "tasks": list(self.tasks),                  # the episode's 4 planned tasks, in order
            "completed": list(self.completed),          # any of the 7 tasks completed so far, in order
            "tasks_completed": len(self.completed),
            "new_completions": list(new),
            "episode_tasks_completed": len(planned),    # how many of the planned 4 are completed
            "is_success": len(planned) == len(self.tasks),
        }

    def render(self) -> np.ndarray:
        """The current frame, (H, W, 3) uint8."""
        if self._renderer is None:
            S = self.image_size
            self.model.vis.quality.offsamples = 0
            self._renderer = gl.make_renderer(self.model, S, S, "kitchen")
            if not _LIVE_ENVS:
                atexit.unregister(_close_all)
                atexit.register(_close_all)
            _LIVE_ENVS.add(self)
            flags = self._renderer.scene.flags
            for f in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
                flags[f] = 0
        self._renderer.update_scene(self.data, self._cam)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            with contextlib.suppress(Exception):  # GL teardown late in interpreter exit
                self._renderer.close()
            self._renderer = None

    # ---- state -----------------------------------------------------------------------------------
    def state(self) -> np.ndarray:
        return self.data.qpos[:STATE_DIM].astype(np.float32)

    def observation(self) -> dict:
        S = self.image_size
        pixels = self.render()[None] if self.render_pixels else np.zeros((1, S, S, 3), np.uint8)
        return {"pixels": pixels, "state": self.state()}

    def set_state(self, qpos, qvel=None) -> None:
        """Put the simulator at ``qpos`` (30,) (velocities ``qvel`` or zero); the arm's actuators hold it."""
        d = self.data
        d.qpos[:] = np.asarray(qpos, dtype=np.float64).reshape(STATE_DIM)
        d.qvel[:] = 0.0 if qvel is None else np.asarray(qvel, dtype=np.float64)
        d.ctrl[:] = d.qpos[:9]
        mujoco.mj_forward(self.model, d)


# ---- dynamo's env-module contract ----------------------------------------------------------------
STATE_ONLY = True   # dynamo collect --state-only: the expert reads the state; make_env(render=False) never renders
# dynamo collect kitchen --set KEY=VALUE: make_env options that change which demonstrations are collected
COLLECT_OPTIONS = {"orders": int,                 # plan each demo from order_pool(orders) instead of all 840 orders
                   "action_noise": float,          # execute the expert's action + N(0, s^2), record the clean one
                   "handover": float}              # the expert's moves hand over at handover x their tolerance
COLLECT_RULES = {"orders": f"[1, {N_ORDERS}]", "action_noise": "[0, 1]", "handover": "[1, 5]"}


def make_env(image_size: int = 96, seed: int | None = None, handover: float = 1.0, **kw) -> KitchenEnv:
    """The env; ``handover`` is not the env's but its expert's (``ExpertConfig.handover``, a collect setting):
    kept on the env as ``expert_handover``, which :func:`make_expert` reads."""
    env = KitchenEnv(image_size=image_size, seed=seed, **kw)
    env.expert_handover = float(handover)
    return env


def make_expert(env: KitchenEnv, **kw):
    from dynamo.envs.experts.kitchen_control import ExpertConfig
    from dynamo.envs.experts.kitchen_expert import KitchenExpert

    if "cfg" not in kw and getattr(env, "expert_handover", 1.0) != 1.0:
        kw["cfg"] = ExpertConfig(handover=env.expert_handover)
    return KitchenExpert(env, **kw)


def episode_metrics(infos: list[dict]) -> dict:
    """Per-episode numbers: ``tasks_completed`` = distinct tasks (of the 7) completed, capped at 4 (the paper's
    metric); ``episode_tasks_completed`` = how many of the episode's 4 planned tasks; ``success`` = all planned."""
    if not infos:
        return {"tasks_completed": 0, "completed": [], "episode_tasks_completed": 0, "success": False}
    last = infos[-1]
    completed = list(last["completed"])
    return {
        "tasks_completed": min(len(completed), N_EPISODE_TASKS),
        "completed": completed,
        "episode_tasks_completed": int(last["episode_tasks_completed"]),
        "success": bool(last["is_success"]),
    }


def aggregate_metrics(per_episode: list[dict]) -> dict:
    """Mean completed tasks (0-4, the paper's number), the fraction with exactly k completed (``tasks_completed_hist``,
    k = 0..4; not named p1 / p2, which for Block Pushing mean "at least 1 / 2 blocks"),
    the fraction that completed all 4 planned tasks (``success_rate``) and the number of episodes."""
    n = len(per_episode)
    k = np.array([int(e["tasks_completed"]) for e in per_episode], dtype=np.int64)
    hist = [float((k == i).mean()) if n else 0.0 for i in range(N_EPISODE_TASKS + 1)]
    out = {"tasks_completed_mean": float(k.mean()) if n else 0.0}
    out["tasks_completed_hist"] = hist
    out["success_rate"] = float(np.mean([bool(e["success"]) for e in per_episode])) if n else 0.0
    out["episodes"] = n
    return out


def episode_task(env: KitchenEnv, seed: int) -> str:
    """The task of evaluation episode ``seed``: the name (:func:`task_name`) of its planned order, the env's fixed
    tasks when it has them, else ``tasks_for_seed(seed)`` (what ``env.reset(seed=seed)`` plans). The rollout harness
    asks for it only for a task-conditioned policy that lists no tasks of its own; one that does (BAKU's
    ``task_names``) is evaluated on its own orders in turn, through :func:`task_reset_options`."""
    return task_name(env.fixed_tasks or tasks_for_seed(seed, orders=env.orders))


def task_reset_options(task) -> dict:
    """The reset options that make an episode plan ``task`` (a name or instruction of an order, :func:`task_order`):
    ``{"tasks": order}``. Unknown -> DynamoError naming it. With this the rollout harness evaluates a task-conditioned
    policy on the orders it was trained on (episode i: its task i % n), as a learned task embedding knows only those."""
    return {"tasks": task_order(task)}


def expert_episode(seed: int, image_size: int = 96, max_steps: int = MAX_STEPS, env: KitchenEnv | None = None) -> dict:
    """One scripted-expert demonstration: frames (T, 1, H, W, 3) uint8, state (T, 30) float32, action (T, 9)
    float32, success (all 4 planned tasks completed), metrics (with ``tasks``, the 4 planned tasks in order,
    and ``tasks_completed``). Frame/state t is the observation action t was chosen from; an episode that
    terminates (4 tasks completed) ends with its terminal observation and a zero action.

    The episode's task is its planned order: ``task`` (:func:`task_name`) and ``instruction``
    (:func:`task_instruction`). ``dynamo collect`` indexes these in order of first appearance (seed order), so a
    store's ``task_names`` lists the orders it holds, not all 840 (7 * 6 * 5 * 4): a policy with one learned
    embedding per task then has a row for each order it saw demonstrated, and is evaluated on those; with 100
    demonstrations most orders appear once, so ``task_encoder`` (instruction embeddings, which share the sub-task
    words across orders) is the setting that can generalise. Compare tasks across stores by name, not index."""
    own = env is None
    env = env or make_env(image_size=image_size, max_steps=max_steps)
    try:
        ep = run_episode(env, make_expert(env), seed, max_steps, terminal_action=TERMINAL_ACTION)
    finally:
        if own:
            env.close()
    out = demonstration(ep, {**episode_metrics(ep["infos"]), "tasks": list(env.tasks)}, seed)
    return {**out, "task": task_name(env.tasks), "instruction": task_instruction(env.tasks)}
