"""A lean operational-space controller for one Baxter arm, on the raw MuJoCo model.

robosuite's ``OSC_POSITION`` spends most of a control step in Python bookkeeping: name lookups,
fresh arrays, three pseudo-inverses and a full mass matrix per arm at every physics substep.
:class:`LeanOSC` computes the *same torque law* (same gains, orientation hold, nullspace
posture term, gravity and Coriolis compensation, torque clipping) for the right arm only, with
preallocated buffers and one compiled kernel (numba, a robosuite dependency) per substep, with
a plain NumPy path as the reference and fallback; the other joints are held by a cheap
gravity-compensated joint PD. The kernel's products are loops in a fixed order, not BLAS:
OpenBLAS picks its kernels, and so a product's last digits, by CPU, and a trajectory of the
robot amplifies them (its SkylakeX kernels, forced on an AMD CPU, gave another trajectory than
the Haswell ones the CPU picks; with the loops, all four kernels tried give the same bits).
``tests/test_baxter.py`` checks the torques against robosuite's own controller on the same
state, and that the kernel calls no BLAS.
"""

from __future__ import annotations

import mujoco
import numba
import numpy as np


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """A contiguous index array as a slice (views instead of copies), else the array."""
    index = np.asarray(index, dtype=int)
    if len(index) and np.array_equal(index, np.arange(index[0], index[0] + len(index))):
        return slice(int(index[0]), int(index[0]) + len(index))
    return index


@numba.njit(cache=True)
def _cholesky(a: np.ndarray) -> tuple[np.ndarray, bool]:
    """Lower Cholesky factor of a small SPD matrix; ``ok`` is False when not positive."""
    k = a.shape[0]
    low = np.zeros((k, k))
    for i in range(k):
        for j in range(i + 1):
            s = a[i, j]
            for m in range(j):
                s -= low[i, m] * low[j, m]
            if i == j:
                if s <= 1e-12:
                    return low, False
                low[i, i] = np.sqrt(s)
            else:
                low[i, j] = s / low[j, j]
    return low, True


@numba.njit(cache=True)
def _cho_solve(low: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve ``(L L^T) x = b`` for ``b`` of shape ``(k,)`` or ``(k, r)``."""
    x = b.copy()
    k = low.shape[0]
    for i in range(k):
        for m in range(i):
            x[i] -= low[i, m] * x[m]
        x[i] /= low[i, i]
    for i in range(k - 1, -1, -1):
        for m in range(i + 1, k):
            x[i] -= low[m, i] * x[m]
        x[i] /= low[i, i]
    return x


@numba.njit(cache=True)
def _matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` of 2-D arrays (any layout: a transpose is read in place) in a fixed order
    (BLAS picks its kernel, and so its last digits, by CPU)."""
    out = np.zeros((a.shape[0], b.shape[1]))
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            s = 0.0
            for m in range(a.shape[1]):
                s += a[i, m] * b[m, j]
            out[i, j] = s
    return out


@numba.njit(cache=True)
def _matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``a @ x`` for a 2-D ``a`` and 1-D ``x``, in a fixed order."""
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        s = 0.0
        for m in range(a.shape[1]):
            s += a[i, m] * x[m]
        out[i] = s
    return out


@numba.njit(cache=True)
def _osc_kernel(
    jac: np.ndarray,
    full_m: np.ndarray,
    qpos: np.ndarray,
    qvel: np.ndarray,
    bias: np.ndarray,
    site_pos: np.ndarray,
    site_mat: np.ndarray,
    goal_pos: np.ndarray,
    goal_ori: np.ndarray,
    q0: np.ndarray,
    arm: np.ndarray,
    gains: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    ctrl: np.ndarray,
) -> bool:
    """The torque law of :class:`LeanOSC` for contiguous joints ``arm = (dof0, qpos0, n,
    actuator0)``, written into ``ctrl``; False (nothing written) when an inertia block is
    not positive definite (a singular Jacobian), for the caller to fall back."""
    d0, p0, n, a0 = arm[0], arm[1], arm[2], arm[3]
    kp, kd, nkp, nkd = gains[0], gains[1], gains[2], gains[3]
    mass = np.ascontiguousarray(full_m[d0 : d0 + n, d0 : d0 + n])
    jarm = np.ascontiguousarray(jac[:, d0 : d0 + n])
    qd = qvel[d0 : d0 + n]
    chol_m, ok = _cholesky(mass)
    if not ok:
        return False
    mi_jt = _cho_solve(chol_m, jarm.T)  # M^-1 J^T, (n, 6)
    lam_inv = _matmul(jarm, mi_jt)
    err = np.empty(6)
    rc = site_mat.reshape(3, 3)
    s = _matmul(goal_ori, rc.T)
    for i in range(3):
        err[i] = goal_pos[i] - site_pos[i]
    err[3] = 0.5 * (s[2, 1] - s[1, 2])
    err[4] = 0.5 * (s[0, 2] - s[2, 0])
    err[5] = 0.5 * (s[1, 0] - s[0, 1])
    force = kp * err - kd * _matvec(jarm, qd)
    chol_p, ok_p = _cholesky(np.ascontiguousarray(lam_inv[:3, :3]))
    chol_r, ok_r = _cholesky(np.ascontiguousarray(lam_inv[3:, 3:]))
    chol_l, ok_l = _cholesky(lam_inv)
    if not (ok_p and ok_r and ok_l):
        return False
    wrench = np.empty(6)
    wrench[:3] = _cho_solve(chol_p, force[:3])
    wrench[3:] = _cho_solve(chol_r, force[3:])
    posture = _matvec(mass, nkp * (q0 - qpos[p0 : p0 + n]) - nkd * qd)
    wrench -= _cho_solve(chol_l, _matvec(mi_jt.T, posture))
    tau = _matvec(jarm.T, wrench) + posture + bias[d0 : d0 + n]
    for i in range(n):
        ctrl[a0 + i] = min(max(tau[i], low[i]), high[i])
    return True


@numba.njit(cache=True)
def _hold_kernel(
    qpos: np.ndarray,
    qvel: np.ndarray,
    bias: np.ndarray,
    joints: np.ndarray,
    q0: np.ndarray,
    gains: np.ndarray,
    low: np.ndarray,
    high: np.ndarray,
    ctrl: np.ndarray,
) -> None:
    """Gravity-compensated joint PD of contiguous joints ``(dof0, qpos0, n, actuator0)``."""
    d0, p0, n, a0 = joints[0], joints[1], joints[2], joints[3]
    for i in range(n):
        tau = bias[d0 + i] + gains[0] * (q0[i] - qpos[p0 + i]) - gains[1] * qvel[d0 + i]
        ctrl[a0 + i] = min(max(tau, low[i]), high[i])


class LeanOSC:
    """Position OSC of one arm's site plus a joint hold for other joints.

    The torque law is robosuite 1.5's ``OSC`` with ``control_ori=False``, ``uncouple_pos_ori``,
    fixed impedance and delta goals in the *world* frame: at each control step the position
    goal is the achieved site position plus the commanded displacement. Every physics substep
    then applies::

        tau = J^T (Lp F + Lr T) + bias + N^T M (kn (q0 - q) - 2 sqrt(kn) qd)

    with ``F = kp e_pos - kd v``, ``T = kp e_ori - kd w``, ``Lp``/``Lr`` the inverses of the
    position/orientation blocks of ``J M^-1 J^T``, ``N = I - M^-1 J^T L J`` and ``L`` the
    inverse of the whole 6x6 block, ``M`` the arm's block of the joint-space inertia, clipped
    to the actuators' range.

    :param model: the MuJoCo model.
    :param data: the MuJoCo data stepped with ``mj_step1``/``mj_step2``.
    :param site: id of the controlled site (the right gripper's grip site).
    :param dofs: qvel indices of the controlled arm's joints.
    :param qpos: qpos indices of the same joints.
    :param actuators: actuator indices driving those joints (torque motors, same order).
    :param kp: task-space stiffness, for position and orientation (robosuite: 150).
    :param damping_ratio: task-space damping ratio (robosuite: 1, critical).
    :param nullspace_kp: stiffness of the posture term pulling to ``q0`` (robosuite: 10).
    :param orientation: ``achieved`` holds the orientation of the start of each control step
        (robosuite's OSC_POSITION, which lets contacts tilt the hand for good); ``home`` holds
        the orientation at :meth:`reset`.
    :param hold_dofs: qvel indices of joints held still (the other arm).
    :param hold_qpos: qpos indices of those joints.
    :param hold_actuators: their torque actuators.
    :param hold_kp: joint stiffness of the hold (N m / rad).
    :param hold_kd: joint damping of the hold (N m s / rad).
    :param jit: use the compiled kernels (needs contiguous joints and actuators).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        site: int,
        dofs: np.ndarray,
        qpos: np.ndarray,
        actuators: np.ndarray,
        kp: float = 150.0,
        damping_ratio: float = 1.0,
        nullspace_kp: float = 10.0,
        orientation: str = "achieved",
        hold_dofs: np.ndarray | None = None,
        hold_qpos: np.ndarray | None = None,
        hold_actuators: np.ndarray | None = None,
        hold_kp: float = 100.0,
        hold_kd: float = 10.0,
        jit: bool = True,
    ) -> None:
        if orientation not in ("achieved", "home"):
            raise ValueError(f"orientation must be 'achieved' or 'home', not {orientation!r}")
        self.model, self.data, self.site = model, data, int(site)
        self.orientation = orientation
        self.dofs, self.qpos = _as_slice(dofs), _as_slice(qpos)
        self.actuators = _as_slice(actuators)
        self.n = len(np.asarray(dofs))
        self.kp = float(kp)
        self.kd = 2.0 * np.sqrt(self.kp) * damping_ratio
        self.nkp = float(nullspace_kp)
        self.nkd = 2.0 * np.sqrt(self.nkp)
        ctrlrange = model.actuator_ctrlrange
        self.low = ctrlrange[self.actuators, 0].copy()
        self.high = ctrlrange[self.actuators, 1].copy()
        self.hold = hold_dofs is not None and len(np.asarray(hold_dofs)) > 0
        if self.hold:
            self.hold_dofs = _as_slice(hold_dofs)  # type: ignore[arg-type]
            self.hold_qpos = _as_slice(hold_qpos)  # type: ignore[arg-type]
            self.hold_actuators = _as_slice(hold_actuators)  # type: ignore[arg-type]
            self.hold_low = ctrlrange[self.hold_actuators, 0].copy()
            self.hold_high = ctrlrange[self.hold_actuators, 1].copy()
        self.hold_gains = np.array([hold_kp, hold_kd], dtype=float)
        # Views of the MuJoCo buffers, fetched once: every attribute access builds a new array.
        self._qpos, self._qvel, self._bias = data.qpos, data.qvel, data.qfrc_bias
        self._ctrl, self._qm = data.ctrl, data.qM
        self._site_pos, self._site_mat = data.site_xpos[self.site], data.site_xmat[self.site]
        self._jac = np.zeros((6, model.nv))
        self._full_m = np.zeros((model.nv, model.nv))
        self.goal_pos = np.zeros(3)
        self.goal_ori = np.eye(3)
        self.q0 = np.zeros(self.n)
        self.hold_q0 = np.zeros(0)
        self.jit = jit and self._contiguous()
        if self.jit:
            # _contiguous(): every index is a slice here
            self._arm = self._packed(self.dofs, self.qpos, self.actuators)  # type: ignore[arg-type]
            self._gains = np.array([self.kp, self.kd, self.nkp, self.nkd])
            if self.hold:
                self._held = self._packed(self.hold_dofs, self.hold_qpos, self.hold_actuators)  # type: ignore[arg-type]
        self.reset()

    def _contiguous(self) -> bool:
        parts = [self.dofs, self.qpos, self.actuators]
        if self.hold:
            parts += [self.hold_dofs, self.hold_qpos, self.hold_actuators]
        return all(isinstance(p, slice) for p in parts)

    @staticmethod
    def _packed(dofs: slice, qpos: slice, actuators: slice) -> np.ndarray:
        return np.array([dofs.start, qpos.start, dofs.stop - dofs.start, actuators.start])

    def reset(self) -> None:
        """Posture targets and goals from the current state (call after ``mj_forward``)."""
        self.q0 = self._qpos[self.qpos].copy()
        if self.hold:
            self.hold_q0 = self._qpos[self.hold_qpos].copy()
        self.home_ori = self._site_mat.reshape(3, 3).copy()
        self.set_goal(np.zeros(3))

    def set_goal(self, delta: np.ndarray) -> None:
        """Goal = achieved site position + ``delta`` (world frame, metres)."""
        np.add(self._site_pos, delta, out=self.goal_pos)
        if self.orientation == "achieved":
            self.goal_ori[:] = self._site_mat.reshape(3, 3)
        else:
            self.goal_ori[:] = self.home_ori

    def set_target(self, target: np.ndarray) -> None:
        """Goal = ``target`` (world frame, metres): robosuite's ``absolute`` input type."""
        self.goal_pos[:] = target
        if self.orientation == "achieved":
            self.goal_ori[:] = self._site_mat.reshape(3, 3)
        else:
            self.goal_ori[:] = self.home_ori

    def _update_jacobian_and_mass(self) -> None:
        jac = self._jac
        mujoco.mj_jacSite(self.model, self.data, jac[:3], jac[3:], self.site)
        mujoco.mj_fullM(self.model, self._full_m, self._qm)

    def torques(self) -> np.ndarray:
        """Arm torques (unclipped) for the current state, as robosuite computes them (NumPy,
        with its pseudo-inverses): the reference of the compiled kernel."""
        self._update_jacobian_and_mass()
        dofs = self.dofs
        mass = (
            self._full_m[dofs, dofs]
            if isinstance(dofs, slice)
            else self._full_m[np.ix_(dofs, dofs)]
        )
        jarm = self._jac[:, dofs]
        qd = self._qvel[dofs]
        # robosuite's orientation_error(desired, current), the sum of column cross products,
        # is the vee of the skew part of Rd Rc^T.
        s = (self.goal_ori @ self._site_mat.reshape(3, 3).T).ravel()
        err = np.empty(6)
        err[:3] = self.goal_pos - self._site_pos
        err[3:] = 0.5 * (s[[7, 2, 3]] - s[[5, 6, 1]])
        mass_inv = np.linalg.inv(mass)
        mi_jt = mass_inv @ jarm.T
        lam_inv = jarm @ mi_jt
        lam = np.linalg.pinv(lam_inv)
        force = self.kp * err - self.kd * (jarm @ qd)
        wrench = np.concatenate(
            [
                np.linalg.pinv(lam_inv[:3, :3]) @ force[:3],
                np.linalg.pinv(lam_inv[3:, 3:]) @ force[3:],
            ]
        )
        # Nullspace posture torques N^T p, with N^T = I - J^T L J M^-1.
        posture = mass @ (self.nkp * (self.q0 - self._qpos[self.qpos]) - self.nkd * qd)
        return jarm.T @ (wrench - lam @ (mi_jt.T @ posture)) + posture + self._bias[dofs]

    def apply(self) -> None:
        """Write clipped torques of the arm and of the held joints into ``data.ctrl``."""
        if self.jit:
            self._update_jacobian_and_mass()
            done = _osc_kernel(
                self._jac,
                self._full_m,
                self._qpos,
                self._qvel,
                self._bias,
                self._site_pos,
                self._site_mat,
                self.goal_pos,
                self.goal_ori,
                self.q0,
                self._arm,
                self._gains,
                self.low,
                self.high,
                self._ctrl,
            )
            if self.hold:
                _hold_kernel(
                    self._qpos,
                    self._qvel,
                    self._bias,
                    self._held,
                    self.hold_q0,
                    self.hold_gains,
                    self.hold_low,
                    self.hold_high,
                    self._ctrl,
                )
            if done:
                return
        # Reference path (and fallback near a singular Jacobian, where pinv is needed).
        self._ctrl[self.actuators] = np.clip(self.torques(), self.low, self.high)
        if self.hold:
            hold = self._bias[self.hold_dofs] + self.hold_gains[0] * (
                self.hold_q0 - self._qpos[self.hold_qpos]
            )
            hold -= self.hold_gains[1] * self._qvel[self.hold_dofs]
            self._ctrl[self.hold_actuators] = np.clip(hold, self.hold_low, self.hold_high)
