"""MuJoCo as a second backend for the serial-chain dynamics (optional: ``pip install fgkin[sim]``).

:func:`arm_mjcf` writes the MJCF model of a :class:`~fgkin_robots.dynamics.SerialChainDynamics` (for
example the :class:`~fgkin_robots.dynamics.HumanArm`) from the same parameters: one body per DH link,
a hinge about the body's z axis, the link's mass, centre of mass and inertia tensor, the joint damping,
gravity, no contacts, MuJoCo's RK4 integrator with the same step. :class:`MujocoArm` runs it under
joint torques and a force at the hand, and renders a run offscreen to an image strip (needs an OpenGL
context: ``MUJOCO_GL=egl`` on a headless machine; :func:`can_render` tells whether it works).
"""

from __future__ import annotations

import os
import tempfile

import numpy as np

from fgkin import DataError, FgkinError

__all__ = ["arm_mjcf", "MujocoArm", "can_render", "headless_gl", "MujocoUnavailableError"]


class MujocoUnavailableError(FgkinError, ImportError):
    """MuJoCo (the optional ``[sim]`` extra) is not installed, or cannot render here."""


def headless_gl() -> str | None:
    """Choose MuJoCo's offscreen OpenGL backend on a machine without a display.

    EGL, else OSMesa, when its library is present; call before mujoco is
    first imported (it reads ``MUJOCO_GL`` at import).

    Returns
    -------
    str or None
        The choice (None: left to MuJoCo).
    """
    import ctypes.util

    if os.environ.get("DISPLAY") or os.environ.get("MUJOCO_GL"):
        return os.environ.get("MUJOCO_GL")
    for backend, lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if ctypes.util.find_library(lib):
            os.environ["MUJOCO_GL"] = backend
            return backend
    return None


def _mujoco():
    headless_gl()
    try:
        import mujoco
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise MujocoUnavailableError("MuJoCo is not installed: pip install 'fgkin[sim]' (or pip install mujoco)") from e
    return mujoco


def _quat(R):
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    R = np.asarray(R, float)
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    x = np.sqrt(max(0.0, 1 + R[0, 0] - R[1, 1] - R[2, 2])) / 2
    y = np.sqrt(max(0.0, 1 - R[0, 0] + R[1, 1] - R[2, 2])) / 2
    z = np.sqrt(max(0.0, 1 - R[0, 0] - R[1, 1] + R[2, 2])) / 2
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _f(v):
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


def arm_mjcf(arm, dt: float = 1e-3, integrator: str = "RK4", radius: float = 0.03) -> str:
    """MJCF text of ``arm`` (a SerialChainDynamics).

    Body ``link{i+1}`` is DH frame ``i`` turned by the joint offset; its hinge turns about z (Rz(theta)), and
    the fixed part ``Tz(d) Tx(a) Rx(alpha)`` of the DH row places the next body and the link's inertia.
    World gravity is ``base_rotation @ gravity``.

    Parameters
    ----------
    arm : SerialChainDynamics
        The chain (SI units).
    dt : float
        Simulation step (s).
    integrator : str
        MuJoCo's integrator (``RK4``, ``Euler``, ``implicit``, ...).
    radius : float
        Radius of the capsules drawn for the links (m).

    Returns
    -------
    str
        The MJCF document.

    Raises
    ------
    DataError
        A non-positive step.
    """
    if not (np.isfinite(dt) and dt > 0):
        raise DataError(f"dt must be positive, got {dt!r}")
    g_world = arm.base_rotation @ arm.gravity
    lines = ['<mujoco model="fgkin_arm">',
             '  <compiler angle="radian" inertiafromgeom="false"/>',
             f'  <option timestep="{dt:.17g}" integrator="{integrator}" gravity="{_f(g_world)}">',
             '    <flag contact="disable"/>',
             '  </option>',
             '  <visual><global offwidth="640" offheight="480"/></visual>',
             '  <worldbody>',
             '    <light pos="0.5 1.5 1.5" dir="-0.3 -1 -1" diffuse="0.8 0.8 0.8"/>',
             '    <camera name="front" pos="1.25 1.05 0.0" xyaxes="-0.66 0.75 0 -0.2 -0.18 0.96"/>',
             '    <geom name="floor" type="plane" pos="0 0 -1.1" size="2 2 0.1" rgba="0.35 0.38 0.42 1" '
             'contype="0" conaffinity="0"/>',
             '    <geom name="torso" type="box" pos="0 -0.2 -0.3" size="0.08 0.16 0.3" rgba="0.6 0.6 0.7 1" '
             'contype="0" conaffinity="0"/>',
             f'    <body name="base" pos="0 0 0" quat="{_f(_quat(arm.base_rotation))}">']
    indent = "      "
    names = list(arm.names)
    for i, (d, a, al, off) in enumerate(arm.dh):
        quat = _quat(_rz(off)) if i == 0 else _quat(_rx(arm.dh[i - 1, 2]) @ _rz(off))
        pos = (0.0, 0.0, 0.0) if i == 0 else (arm.dh[i - 1, 1], 0.0, arm.dh[i - 1, 0])
        R = _rx(al)
        com = np.array([a, 0.0, d]) + R @ arm.com[i]
        In = R @ arm.inertia[i] @ R.T
        full = [In[0, 0], In[1, 1], In[2, 2], In[0, 1], In[0, 2], In[1, 2]]
        lines.append(f'{indent}<body name="link{i + 1}" pos="{_f(pos)}" quat="{_f(quat)}">')
        lines.append(f'{indent}  <joint name="{names[i]}" type="hinge" axis="0 0 1" damping="{arm.damping[i]:.17g}" '
                     'armature="0" frictionloss="0" limited="false"/>')
        lines.append(f'{indent}  <inertial pos="{_f(com)}" mass="{arm.mass[i]:.17g}" fullinertia="{_f(full)}"/>')
        if abs(a) + abs(d) > 1e-9:
            lines.append(f'{indent}  <geom type="capsule" fromto="0 0 0 {a:.17g} 0 {d:.17g}" size="{radius}" '
                         'rgba="0.85 0.55 0.4 1" contype="0" conaffinity="0"/>')
        indent += "  "
    last = arm.n - 1
    hand = np.array([arm.dh[last, 1], 0.0, arm.dh[last, 0]]) + _rx(arm.dh[last, 2]) @ arm.tool
    lines.append(f'{indent}<site name="hand" pos="{_f(hand)}" size="{1.4 * radius}" rgba="0.2 0.4 0.9 1"/>')
    for _ in range(arm.n):
        indent = indent[:-2]
        lines.append(f"{indent}</body>")
    lines += ["    </body>", "  </worldbody>", "</mujoco>"]
    return "\n".join(lines)


def can_render() -> tuple[bool, str]:
    """Whether offscreen rendering works here, and why not.

    Returns
    -------
    ok : bool
        True if a frame can be rendered.
    reason : str
        Why not (empty when it works).
    """
    try:
        mujoco = _mujoco()
        m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><geom type="sphere" size="0.1"/></worldbody></mujoco>')
        r = mujoco.Renderer(m, 16, 16)
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        r.update_scene(d)
        r.render()
        r.close()
        return True, ""
    except Exception as e:  # noqa: BLE001 - any GL failure means no rendering
        return False, f"{type(e).__name__}: {e}"


class MujocoArm:
    """The same arm in MuJoCo.

    Parameters
    ----------
    arm : SerialChainDynamics
    dt : float
        Step, s.
    integrator : str
        MuJoCo integrator ("RK4" matches :func:`fgkin_robots.dynamics.simulate`).
    """

    def __init__(self, arm, dt: float = 1e-3, integrator: str = "RK4"):
        mujoco = _mujoco()
        self.arm = arm
        self.dt = float(dt)
        self.xml = arm_mjcf(arm, dt, integrator)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self._hand_body = self.model.body(f"link{arm.n}").id
        self._hand_site = self.model.site("hand").id

    def _set(self, q, qd=None):
        mujoco = _mujoco()
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0 if qd is None else qd
        self.data.qfrc_applied[:] = 0.0
        self.data.xfrc_applied[:] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def mass_matrix(self, q):
        """Joint-space inertia matrix from ``mj_fullM``.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (n, n)
            kg m^2.
        """
        mujoco = _mujoco()
        self._set(q)
        M = np.zeros((self.model.nv, self.model.nv))
        try:
            mujoco.mj_fullM(self.model, self.data, M)  # MuJoCo >= 3.4 signature
        except TypeError:
            mujoco.mj_fullM(self.model, M, self.data.qM)
        return M

    def bias(self, q, qd):
        """Coriolis, centrifugal and gravity torques (``qfrc_bias``).

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).
        qd : array_like of shape (n,)
            Joint velocities (rad/s).

        Returns
        -------
        ndarray of shape (n,)
            N m.
        """
        self._set(q, qd)
        return self.data.qfrc_bias.copy()

    def hand(self, q):
        """Hand position in world coordinates.

        Parameters
        ----------
        q : array_like of shape (n,)
            Joint angles (rad).

        Returns
        -------
        ndarray of shape (3,)
            m.
        """
        self._set(q)
        return self.data.site_xpos[self._hand_site].copy()

    def simulate(self, q0, qd0, tau, fext=None):
        """Integrate under joint torques and a hand force.

        Parameters
        ----------
        q0, qd0 : array_like of shape (n,)
            Initial joint angles (rad) and velocities (rad/s).
        tau : array_like of shape (T, n)
            Joint torques per step (N m).
        fext : array_like of shape (T, 3), optional
            World-frame hand force per step (N).

        Returns
        -------
        q, qd : ndarray of shape (T + 1, n)
            Joint angles and velocities at every step, the start included.
        """
        mujoco = _mujoco()
        tau = np.asarray(tau, float).reshape(-1, self.arm.n)
        T = len(tau)
        self._set(q0, qd0)
        q_out, v_out = np.empty((T + 1, self.arm.n)), np.empty((T + 1, self.arm.n))
        q_out[0], v_out[0] = self.data.qpos, self.data.qvel
        for t in range(T):
            self.data.qfrc_applied[:] = tau[t]
            if fext is not None:
                # a force at the hand: the same force at the body's centre of mass plus its moment
                f = np.asarray(fext[t], float)
                r = self.data.site_xpos[self._hand_site] - self.data.xipos[self._hand_body]
                self.data.xfrc_applied[self._hand_body, :3] = f
                self.data.xfrc_applied[self._hand_body, 3:] = np.cross(r, f)
            mujoco.mj_step(self.model, self.data)
            q_out[t + 1], v_out[t + 1] = self.data.qpos, self.data.qvel
        return q_out, v_out

    def render_strip(self, q_traj, n_frames: int = 6, width: int = 240, height: int = 240, camera: str = "front"):
        """Frames of the arm at evenly spaced rows of a trajectory, side by side.

        Parameters
        ----------
        q_traj : array_like of shape (T, n)
            Joint angles (rad).
        n_frames : int
            Frames rendered.
        width, height : int
            Size of each frame (pixels).
        camera : str
            Name of the model's camera.

        Returns
        -------
        ndarray of uint8, shape (height, n_frames * width, 3)
            RGB image.

        Raises
        ------
        MujocoUnavailableError
            When no OpenGL context can be created (set ``MUJOCO_GL=egl`` or ``osmesa`` headless).
        """
        mujoco = _mujoco()
        ok, why = can_render()
        if not ok:
            raise MujocoUnavailableError(f"offscreen rendering is not available here ({why})")
        q_traj = np.asarray(q_traj, float)
        rows = np.linspace(0, len(q_traj) - 1, int(n_frames)).round().astype(int)
        r = mujoco.Renderer(self.model, height, width)
        frames = []
        try:
            for i in rows:
                self._set(q_traj[i])
                r.update_scene(self.data, camera=camera)
                frames.append(r.render().copy())
        finally:
            r.close()
        return np.concatenate(frames, axis=1)

    def save_strip(self, path, q_traj, **kw) -> str:
        """Render :meth:`render_strip` to a PNG file (written atomically).

        Parameters
        ----------
        path : str or path-like
            The PNG file.
        q_traj : array_like of shape (T, n)
            Joint angles (rad).
        **kw
            Keywords of :meth:`render_strip`.

        Returns
        -------
        str
            The path.
        """
        import matplotlib.image

        img = self.render_strip(q_traj, **kw)
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(suffix=".png", dir=folder)
        os.close(fd)
        try:
            matplotlib.image.imsave(tmp, img)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.remove(tmp)
            raise
        return path
