"""Fast offscreen rendering of the LIBERO Goal scene: a render-only copy of its model with decimated meshes.

LIBERO's scene has ~250k mesh triangles (the akita bowl 42k, the robot's pedestal 33k, each Panda link 12-15k),
which robosuite draws with reflections and 4x multisampling: ~3 two-camera renders/s on mesa's llvmpipe.
``SceneRenderer`` compiles a second ``mujoco.MjModel`` from the env's XML in which each visible mesh above
``MIN_FACES`` triangles is replaced by a quadric-decimated copy keeping ``decimate`` of its triangles
(``fast-simplification``), and draws it with shadows, reflections, skybox and multisampling off. Physics stays
on the env's sim: ``render(qpos)`` runs the kinematics only and returns ``(V, H, W, 3)`` uint8 frames the right
way up (robosuite's come out upside down). Collision geoms (group 0) are hidden, as in robosuite.

Decimation welds a mesh's corners by position (and texture coordinate, when a geom drawing it is textured, so UV
seams stay seams; such a mesh keeps its open borders, so seams do not crack, and each kept vertex its texture
coordinate). The vertices go back through ``MjSpec`` in the mesh file's frame (undoing the compiler's centring,
``mesh_pos`` / ``mesh_quat``), so the compiler places the geoms where the originals were. Each decimated mesh is
cached as ``.npz`` under ``$DYNAMO_CACHE/libero_meshes`` (default ``~/.cache/dynamo``), keyed by a hash of its
source file, scale and ratio, written atomically (the first build spends ~2 s decimating). Without
``fast-simplification`` the full meshes are drawn, with a warning.

LIBERO places the fixtures (cabinet, stove, wine rack) at each reset by editing ``model.body_pos`` /
``body_quat``, not ``qpos``: call ``sync(env_sim)`` after every reset (the constructor syncs once; geom and site
colours are copied too).

Measured by benchmarks/libero_render.py on 2 CPU cores (one busy with other work; ranges over three runs), mesa
llvmpipe; renders/s counts calls that draw both cameras; MAD: mean |pixel difference| (0-255) to robosuite's
frames of the same state, agentview / wrist::

                                            renders/s 64 px   128 px    MAD 64 px   128 px
    robosuite (reflections, 4x MSAA)                 2.7-3.9   2.8-3.4
    decimate=None (full meshes, flags off)          10.2-13.4   9.5-12.5   5.5 / 4.3   3.9 / 2.7
    decimate=0.1 (the default)                        36-47     35-43     5.9 / 4.9   4.5 / 3.3
    decimate=0.1, msaa=4                              17-21     15-21     3.4 / 1.9   3.1 / 1.6
    decimate=0.1, msaa=4, reflections=True          10.4-10.9   8.8-9.1   1.5 / 1.9   1.3 / 1.6

i.e. the default is 9-14x robosuite (LIBERO's env: 38-56 steps/s without cameras, 2.5-4.0 with robosuite's,
19-22 with this renderer). 48k of the 239k visible triangles are left (meshes under MIN_FACES keep their 24k;
the pedestal, an open mesh, stops at 5.9k). The default's frames differ from robosuite's mostly by the stove's
top (dark grey, not white: the scene's only mirror, a second pass) and harder edges. Image size matters little
(llvmpipe is bound by triangles and draw calls); the lights cast no shadows, so that flag changes nothing. A
reset moves the fixtures by up to 1.7 cm: unsynced frames then differ by 4-7 MAD.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
import warnings
import weakref
from pathlib import Path

import numpy as np

from dynamo.envs import gl

gl.prepare()                   # MUJOCO_GL=egl unless the user chose; triton before mesa's LLVM

import mujoco  # noqa: E402

try:
    import fast_simplification
except ImportError:  # pragma: no cover - only without the package
    fast_simplification = None

CAMERAS = ("agentview", "robot0_eye_in_hand")
MIN_FACES = 2000               # meshes with fewer triangles are drawn as they are
_FORMAT = 2                    # bump to invalidate the cache when the decimation changes
_LIVE: weakref.WeakSet = weakref.WeakSet()


def _close_all() -> None:
    """Free GL contexts at exit before mujoco's EGL teardown (registered after it, so run before it)."""
    for r in list(_LIVE):
        r.close()


def cache_dir(override: str | os.PathLike | None = None) -> Path:
    """Where decimated meshes are kept: ``override``, else ``$DYNAMO_CACHE/libero_meshes``, else ~/.cache/dynamo."""
    if override is not None:
        return Path(override)
    return Path(os.environ.get("DYNAMO_CACHE", Path.home() / ".cache" / "dynamo")) / "libero_meshes"


def _raw_mesh(m: mujoco.MjModel, i: int):
    """Mesh ``i``'s (vertices in the asset file's frame, scaled; faces; per-vertex texcoords or None)."""
    v0, nv, f0, nf = m.mesh_vertadr[i], m.mesh_vertnum[i], m.mesh_faceadr[i], m.mesh_facenum[i]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, m.mesh_quat[i])
    verts = m.mesh_vert[v0:v0 + nv].astype(np.float64) @ rot.reshape(3, 3).T + m.mesh_pos[i]
    faces = m.mesh_face[f0:f0 + nf]
    if m.mesh_texcoordadr[i] < 0:
        return verts, faces, None, None
    t0 = m.mesh_texcoordadr[i]
    return verts, faces, m.mesh_texcoord[t0:t0 + m.mesh_texcoordnum[i]], m.mesh_facetexcoord[f0:f0 + nf]


def decimate_mesh(verts, faces, uv=None, uv_faces=None, ratio: float = 0.1):
    """Quadric decimation to ~``ratio`` of the triangles -> (vertices, faces, per-vertex uv or None)."""
    corners = verts[faces].reshape(-1, 3)
    if uv is not None:
        corners = np.concatenate([corners, uv[uv_faces].reshape(-1, 2)], axis=1)
    welded, inverse = np.unique(corners, axis=0, return_inverse=True)
    tri = inverse.reshape(-1, 3)
    tri = tri[(tri[:, 0] != tri[:, 1]) & (tri[:, 1] != tri[:, 2]) & (tri[:, 0] != tri[:, 2])]
    pts = np.ascontiguousarray(welded[:, :3])
    _, _, collapses = fast_simplification.simplify(pts, tri, target_reduction=1.0 - ratio,
                                                   return_collapses=True, preserve_border=uv is not None)
    new_pts, new_tri, mapping = fast_simplification.replay_simplification(pts, tri, collapses)
    if uv is None:
        return new_pts, new_tri, None
    # each new vertex takes the texcoord of the nearest old vertex mapped to it (the one that survived)
    keep = np.flatnonzero(mapping >= 0)
    dist = np.linalg.norm(pts[keep] - new_pts[mapping[keep]], axis=1)
    keep = keep[np.lexsort((dist, mapping[keep]))]          # grouped by new vertex, nearest first
    new_ids, first = np.unique(mapping[keep], return_index=True)
    new_uv = np.zeros((len(new_pts), 2))
    new_uv[new_ids] = welded[keep[first], 3:]
    return new_pts, new_tri, new_uv


def _cached_decimation(m, i, spec_mesh, keep_uv: bool, ratio: float, folder: Path):
    verts, faces, uv, uv_faces = _raw_mesh(m, i)
    h = hashlib.sha1(repr((_FORMAT, ratio, keep_uv, list(spec_mesh.scale))).encode())
    if spec_mesh.file and os.path.isfile(spec_mesh.file):
        h.update(Path(spec_mesh.file).read_bytes())
    else:
        h.update(verts.tobytes() + faces.tobytes())
    path = folder / f"{Path(spec_mesh.file or spec_mesh.name).stem}-{h.hexdigest()[:16]}.npz"
    if path.is_file():
        with np.load(path) as z:
            return z["vert"], z["face"], (z["uv"] if keep_uv else None)
    v, f, t = decimate_mesh(verts, faces, uv if keep_uv else None, uv_faces, ratio)
    folder.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, vert=v, face=f, uv=np.zeros((0, 2)) if t is None else t)
    os.replace(tmp, path)
    return v, f, t


def build_render_model(model: mujoco.MjModel, xml: str, decimate: float | None = 0.1, cache=None,
                       visible_groups=(1, 2)) -> mujoco.MjModel:
    """Compile ``xml`` again with the meshes of ``model`` above MIN_FACES drawn by geoms of ``visible_groups``
    replaced by decimated copies (``decimate`` None: unchanged)."""
    spec = mujoco.MjSpec.from_string(xml)
    if decimate is not None:
        folder = cache_dir(cache)
        for sm in spec.meshes:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MESH, sm.name)
            geoms = np.flatnonzero((model.geom_type == mujoco.mjtGeom.mjGEOM_MESH) & (model.geom_dataid == i)
                                   & np.isin(model.geom_group, visible_groups))
            if i < 0 or len(geoms) == 0 or model.mesh_facenum[i] <= MIN_FACES:
                continue
            mats = model.geom_matid[geoms]
            keep_uv = model.mesh_texcoordadr[i] >= 0 and bool((model.mat_texid[mats[mats >= 0]] >= 0).any())
            v, f, t = _cached_decimation(model, i, sm, keep_uv, float(decimate), folder)
            sm.file, sm.content_type, sm.scale = "", "", [1.0, 1.0, 1.0]
            sm.uservert, sm.userface = v.ravel(), f.ravel()
            sm.usernormal, sm.userfacenormal = [], []
            sm.usertexcoord, sm.userfacetexcoord = ([], []) if t is None else (t.ravel(), f.ravel())
    rm = spec.compile()
    got, want = (rm.nq, rm.nbody, rm.ngeom), (model.nq, model.nbody, model.ngeom)
    if got != want:
        raise ValueError(f"libero_render: the render model's (nq, nbody, ngeom) = {got} differ from the env "
                         f"model's {want}: the XML must be this env's (sim.model.get_xml())")
    return rm


def _mj_model(sim_model) -> mujoco.MjModel:
    """A mujoco.MjModel from itself, a robosuite MjModel wrapper, or a robosuite MjSim."""
    obj = getattr(sim_model, "model", sim_model) if not isinstance(sim_model, mujoco.MjModel) else sim_model
    return getattr(obj, "_model", obj)


class SceneRenderer:
    """Both LIBERO cameras from a render-only, decimated copy of the scene's model.

    ``sim_model``: the env's robosuite ``MjSim`` (or its ``sim.model``, or the plain ``mujoco.MjModel``); ``xml``:
    its MJCF (default ``sim.model.get_xml()``; required for a plain MjModel). ``SceneRenderer(model, xml, size)``
    works too. ``decimate``: fraction of triangles kept (None: full meshes); ``msaa``: multisamples per pixel
    (robosuite draws with mujoco's default 4; 0 is ~2x faster, with harder edges); ``reflections``: draw the
    stove's mirror-like top as robosuite does (white instead of dark grey; ~2x slower)."""

    def __init__(self, sim_model, image_size: int, xml: str | None = None, cameras=CAMERAS,
                 decimate: float | None = 0.1, cache_dir=None, msaa: int = 0, reflections: bool = False):
        if isinstance(image_size, str):          # called as (sim_model, xml, image_size)
            xml, image_size = image_size, xml
        if xml is None:
            holder = getattr(sim_model, "model", sim_model)
            if not hasattr(holder, "get_xml"):
                raise ValueError("libero_render: pass xml= for a plain mujoco.MjModel")
            xml = holder.get_xml()
        if decimate is not None and not 0 < decimate < 1:
            raise ValueError(f"libero_render: decimate is the fraction of triangles kept, in (0, 1), got {decimate}")
        if decimate is not None and fast_simplification is None:
            warnings.warn("libero_render: fast-simplification is not installed; drawing the full meshes "
                          "(pip install fast-simplification)", stacklevel=2)
            decimate = None
        src = _mj_model(sim_model)
        self.model = build_render_model(src, xml, decimate, cache_dir)
        self.data = mujoco.MjData(self.model)
        self.size = S = int(image_size)
        self.cameras = tuple(cameras)
        vis = self.model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, S), max(vis.offheight, S)
        self.model.vis.quality.offsamples = int(msaa)
        self.option = mujoco.MjvOption()
        self.option.geomgroup[0] = 0            # collision geoms hidden, as robosuite draws
        self._renderer = mujoco.Renderer(self.model, S, S)
        if not _LIVE:
            atexit.unregister(_close_all)
            atexit.register(_close_all)
        _LIVE.add(self)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(reflections)
        self._frames = np.zeros((len(self.cameras), S, S, 3), np.uint8)
        self.sync(src)

    def sync(self, sim_model) -> None:
        """Copy what LIBERO edits in the model at run time (fixture poses, colours) from the env's model."""
        src, m = _mj_model(sim_model), self.model
        m.body_pos[:], m.body_quat[:] = src.body_pos, src.body_quat
        m.geom_rgba[:], m.site_rgba[:] = src.geom_rgba, src.site_rgba

    def render(self, qpos: np.ndarray) -> np.ndarray:
        """(V, H, W, 3) uint8 frames at ``qpos``, cameras in order, the right way up (a fresh array)."""
        d = self.data
        d.qpos[:] = np.asarray(qpos, dtype=np.float64).reshape(self.model.nq)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        mujoco.mj_camlight(self.model, d)
        for v, cam in enumerate(self.cameras):
            self._renderer.update_scene(d, camera=cam, scene_option=self.option)
            self._renderer.render(out=self._frames[v])
        return self._frames.copy()

    def close(self) -> None:
        if self._renderer is not None:
            with contextlib.suppress(Exception):    # GL teardown late in interpreter exit
                self._renderer.close()
            self._renderer = None
