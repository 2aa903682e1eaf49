"""What each visual effect costs per frame in the kitchen scene (mujoco.Renderer, software GL), and EGL vs OSMesa.

    OMP_NUM_THREADS=1 python docs/results/kitchen/render_probe.py            # runs itself once per backend
    PROBE_QUICK=1 MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa python docs/results/kitchen/render_probe.py  # one

Milliseconds per frame (mean of 10 after 2 warm-up frames) of dynamo.envs.kitchen's camera at 96 px, for the
scene as the XML sets it up (shadows, reflections, skybox, 8x multisampling), one effect at a time, none
(dynamo's setting), and none with the arm's full visual meshes. Prints one JSON line per GL backend.
"""

import json
import os
import subprocess
import sys
import time

if __name__ == "__main__" and "MUJOCO_GL" not in os.environ:
    for gl in ("egl", "osmesa"):
        r = subprocess.run([sys.executable, __file__], env={**os.environ, "MUJOCO_GL": gl, "PYOPENGL_PLATFORM": gl},
                           capture_output=True, text=True, check=False)
        print(r.stdout.strip() or f'{{"MUJOCO_GL": "{gl}", "error": {json.dumps(r.stderr.strip()[-300:])}}}')
    sys.exit(0)

import mujoco  # noqa: E402

from dynamo.envs import kitchen as kt  # noqa: E402

F = mujoco.mjtRndFlag
EFFECTS = {"shadow": F.mjRND_SHADOW, "reflection": F.mjRND_REFLECTION, "skybox": F.mjRND_SKYBOX}


def ms_per_frame(effects=(), samples=0, light_arm=True, size=96, n=10):
    env = kt.make_env(image_size=size, light_arm=light_arm)
    env.reset(seed=0)
    m = env.model
    m.vis.quality.offsamples = samples
    r = mujoco.Renderer(m, size, size)
    for name, flag in EFFECTS.items():
        r.scene.flags[flag] = name in effects
    for _ in range(2):
        r.update_scene(env.data, env._cam)
        r.render()
    t0 = time.perf_counter()
    for _ in range(n):
        r.update_scene(env.data, env._cam)
        r.render()
    out = (time.perf_counter() - t0) / n * 1000
    r.close()
    env.close()
    return round(out, 1)


if os.environ.get("PROBE_QUICK"):   # only dynamo's setting (for interleaved EGL/OSMesa runs on a busy box)
    print(json.dumps({"MUJOCO_GL": os.environ["MUJOCO_GL"], "size": 96,
                      "ms_per_frame": {"none (dynamo)": ms_per_frame(n=30), "none, 224 px": ms_per_frame(size=224, n=30)}}))
    sys.exit(0)

res = {"MUJOCO_GL": os.environ["MUJOCO_GL"], "size": 96, "ms_per_frame": {
    "xml_defaults (shadow+reflection+skybox, 8x MSAA)": ms_per_frame(tuple(EFFECTS), samples=8),
    "shadow only": ms_per_frame(("shadow",)),
    "reflection only": ms_per_frame(("reflection",)),
    "skybox only": ms_per_frame(("skybox",)),
    "4x MSAA only": ms_per_frame(samples=4),
    "none (dynamo)": ms_per_frame(),
    "none, full arm meshes": ms_per_frame(light_arm=False),
    "none, 224 px": ms_per_frame(size=224),
    "none, 224 px, full arm meshes": ms_per_frame(size=224, light_arm=False),
}}
print(json.dumps(res))
