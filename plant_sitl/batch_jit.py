"""Optional compiled inner loop of :mod:`plant_sitl.batch` (numba, ``pip install '.[fast]'``).

The same closed loop as the numpy path, written per member in the scalar form of sim.py and
the laws (same expressions, same operation order, the C library's sin/cos/exp/pow/asin/atan2,
CPython's hypot algorithm), compiled with numba without fast-math, so it is bit-identical to
both ``plant_sitl.sim.run`` and the numpy path (the tests check it). It steps one chunk of the
run for every member and fills the same chunk buffers the numpy path fills; setup,
disturbances, the trajectory table and the metric sinks stay in :mod:`plant_sitl.batch`.
"""

from __future__ import annotations

import math

import numpy as np

from . import batch as _batch

try:
    import numba
    from numba import njit
    AVAILABLE = True
except ImportError:          # the numpy path is used
    AVAILABLE = False
    numba = None

# rows of the per-member scalar table PM
PM_ROWS = ("im", "g", "a1", "a2", "a3", "jr", "kt", "kt_l", "ktau", "lo", "hi",
           "p_inv", "p_negm", "p_g", "p_tmin", "p_tmax", "p_margin", "p_use_margin", "p_has_tilt",
           "p_tan_tilt", "p_freeze", "a_inv", "a_freeze", "m00", "m01", "m10", "m11", "negw2", "w_2",
           "p_negk2", "p_gs", "p_gdt", "p_leak", "p_emod", "p_active", "p_bound",
           "a_negk2", "a_gs", "a_gdt", "a_leak", "a_emod", "a_active", "a_bound",
           "n_link", "n_tel", "hover_thrust", "hover_yaw")
PMI = {name: i for i, name in enumerate(PM_ROWS)}
# rows of the per-member 3-vector table PV (rows, 3, B)
PV_ROWS = ("negk", "ij", "kd", "p_alpha", "p_beta", "p_c1", "p_c2", "a_alpha", "a_beta", "a_c1",
           "a_c2", "a_tm", "a_negJ")
PVI = {name: i for i, name in enumerate(PV_ROWS)}
# rows of the streaming-metric accumulator MA (27, B)
MA_ROWS = ("sq_x", "sq_y", "sq_z", "cnt", "emax", "last5", "last10", "tilt", "nonfinite",
           "att_sq_r", "att_sq_p", "att_cnt", "tv_r", "tv_p", "tv_y", "thr_tv", "prev_r", "prev_p",
           "prev_y", "prev_thr", "has_prev", "t_first", "t_last", "n_ctrl", "sat_cnt", "nn_pos", "nn_att")
_KIND = {"sign": 0, "sat": 1, "tanh": 2}


def pack(bs) -> tuple[np.ndarray, np.ndarray]:
    """PM (rows, B) and PV (rows, 3, B) from a BatchSim's per-member arrays."""
    B = bs.B
    pr, ar = bs.p_rbf, bs.a_rbf
    vals = {
        "im": bs.im, "g": bs.g, "a1": bs.A12[0], "a2": bs.A12[1], "a3": bs.A3, "jr": bs.JR,
        "kt": bs.kt, "kt_l": bs.kt_l, "ktau": bs.ktau, "lo": bs.lo, "hi": bs.hi,
        "p_inv": bs.p_inv, "p_negm": bs.p_negm, "p_g": bs.p_g, "p_tmin": bs.p_tmin,
        "p_tmax": bs.p_tmax, "p_margin": bs.p_margin, "p_use_margin": bs.p_use_margin,
        "p_has_tilt": bs.p_has_tilt, "p_tan_tilt": bs.p_tan_tilt, "p_freeze": bs.p_freeze,
        "a_inv": bs.a_inv, "a_freeze": bs.a_freeze, "m00": bs.f_m[0], "m01": bs.f_m[1],
        "m10": bs.f_m[2], "m11": bs.f_m[3], "negw2": bs.f_negw2, "w_2": bs.f_w_2,
        "p_negk2": pr.neg_k2, "p_gs": pr.g, "p_gdt": pr.gdt, "p_leak": pr.leak, "p_emod": pr.emod,
        "p_active": pr.active, "p_bound": pr.bound,
        "a_negk2": ar.neg_k2, "a_gs": ar.g, "a_gdt": ar.gdt, "a_leak": ar.leak, "a_emod": ar.emod,
        "a_active": ar.active, "a_bound": ar.bound,
        "n_link": bs.n_link, "n_tel": bs.n_tel, "hover_thrust": bs.hover_thrust,
        "hover_yaw": np.full(B, bs.traj(0.0).yaw_rad),
    }
    PM = np.empty((len(PM_ROWS), B))
    for name, i in PMI.items():
        PM[i] = np.asarray(vals[name], dtype=float)
    vv = {"negk": bs.NEGK, "ij": bs.IJ, "kd": bs.KD, "p_alpha": bs.p_alpha, "p_beta": bs.p_beta,
          "p_c1": bs.p_c1, "p_c2": bs.p_c2, "a_alpha": bs.a_alpha, "a_beta": bs.a_beta,
          "a_c1": bs.a_c1, "a_c2": bs.a_c2, "a_tm": bs.a_tm, "a_negJ": bs.a_negJ}
    PV = np.empty((len(PV_ROWS), 3, B))
    for name, i in PVI.items():
        PV[i] = vv[name]
    return PM, PV


if AVAILABLE:
    _opts = dict(nogil=True, cache=True, fastmath=False, error_model="numpy")

    _two_square = njit(**_opts)(_batch._two_square)     # the same Veltkamp-Dekker split

    @njit(**_opts)
    def _hypot(z, n):
        """CPython 3.11+ math.hypot(*z[:n]) (vector_norm), bit-exact for normal inputs."""
        mx = 0.0
        found_nan = False
        for i in range(n):
            a = abs(z[i])
            if a != a:
                found_nan = True
            elif a > mx:
                mx = a
        if math.isinf(mx):
            return mx
        if found_nan:
            return math.nan
        if mx == 0.0 or n <= 1:
            return mx
        m, e = math.frexp(mx)
        if e < -1021:
            # subnormal range: scale like CPython (vec / DBL_MIN), once
            dmin = 2.2250738585072014e-308
            zz = np.empty(n)
            for i in range(n):
                zz[i] = z[i] / dmin
            return dmin * _hypot(zz, n)
        scale = math.ldexp(1.0, -e)
        csum = 1.0
        f1 = 0.0
        f2 = 0.0
        for i in range(n):
            hi, lo = _two_square(z[i] * scale)
            s = csum + hi
            f2 += (csum - s) + hi
            csum = s
            f1 += lo
        h = math.sqrt(csum - 1.0 + (f1 + f2))
        hi, lo = _two_square(h)
        s = csum - hi
        f2 += (csum - s) - hi
        f1 -= lo
        x = s - 1.0 + (f1 + f2)
        h += x / (2.0 * h)
        return h / scale

    @njit(**_opts)
    def _surf(e, d, alpha, beta):
        if e > 0.0:
            return d + alpha * e ** beta
        if e < 0.0:
            return d + -alpha * (-e) ** beta
        return d + 0.0

    @njit(**_opts)
    def _sw(kind, s, inv):
        if kind == 0:
            return 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
        x = s * inv
        if kind == 1:
            return 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
        return math.tanh(x)

    @njit(**_opts)
    def _basis(z, n_in, inv_scale, unit, negk2, lin, const, nodes, phi):
        """phi (in place); returns True when some phi_j != 0 (RbfNetwork.basis)."""
        if not unit:
            for i in range(n_in):
                z[i] = z[i] * inv_scale[i]
        s1 = 0.0
        for i in range(n_in):
            s1 += z[i]
        h = _hypot(z, n_in)
        s2 = h * h
        base = negk2 * s2
        anyp = False
        for j in range(nodes):
            v = math.exp(base + lin[j] * s1 + const[j])
            phi[j] = v
            if v != 0.0:
                anyp = True
        return anyp

    @njit(**_opts)
    def _update(W, b, phi, anyp, nodes, s0, s1, s2, gam_active, gs, gdt, leak, emod, bound):
        """RbfNetwork.update on W[:, :, b] in place."""
        forget = leak
        if emod != 0.0:
            forget += emod * math.sqrt(s0 * s0 + s1 * s1 + s2 * s2)
        if not gam_active:
            return
        if (not anyp) and forget == 0.0:
            return
        decay = 1.0
        if forget != 0.0:
            decay = 1.0 - gdt * forget
            if decay < 0.0:
                decay = 0.0
        g0 = gs * s0
        g1 = gs * s1
        g2 = gs * s2
        for j in range(nodes):
            if forget != 0.0:
                W[j, 0, b] = W[j, 0, b] * decay
                W[j, 1, b] = W[j, 1, b] * decay
                W[j, 2, b] = W[j, 2, b] * decay
            W[j, 0, b] = W[j, 0, b] + phi[j] * g0
            W[j, 1, b] = W[j, 1, b] + phi[j] * g1
            W[j, 2, b] = W[j, 2, b] + phi[j] * g2
        if bound < math.inf:
            n0 = 0.0
            n1 = 0.0
            n2_ = 0.0
            for j in range(nodes):
                n0 += W[j, 0, b] * W[j, 0, b]
                n1 += W[j, 1, b] * W[j, 1, b]
                n2_ += W[j, 2, b] * W[j, 2, b]
            n2 = n0 + n1 + n2_
            if n2 > bound * bound:
                f = bound / math.sqrt(n2)
                for j in range(nodes):
                    W[j, 0, b] = W[j, 0, b] * f
                    W[j, 1, b] = W[j, 1, b] * f
                    W[j, 2, b] = W[j, 2, b] * f

    @njit(**_opts)
    def _wnorm(W, b, nodes):
        n0 = 0.0
        n1 = 0.0
        n2 = 0.0
        for j in range(nodes):
            n0 += W[j, 0, b] * W[j, 0, b]
            n1 += W[j, 1, b] * W[j, 1, b]
            n2 += W[j, 2, b] * W[j, 2, b]
        return math.sqrt(0.0 + n0 + n1 + n2)

    @njit(inline="always", **_opts)
    def _output(anyp, W, b, phi, nodes):
        """RbfNetwork.output for member b: y = W^T phi (0 when every Gaussian underflowed)."""
        y0 = 0.0; y1 = 0.0; y2 = 0.0
        if anyp:
            for j in range(nodes):
                y0 += W[j, 0, b] * phi[j]
            for j in range(nodes):
                y1 += W[j, 1, b] * phi[j]
            for j in range(nodes):
                y2 += W[j, 2, b] * phi[j]
        return y0, y1, y2

    @njit(inline="always", **_opts)     # inlined into both laws (numba IR)
    def _tsmc_axes(PV, b, row, e0, e1, e2, d0, d1, d2, z, errors, n_in, isc, unit, negk2, lin,
                   const, W, phi, nodes, kind, inv):
        """What both ANN-TSMC laws do per axis (TerminalSlidingSurface, RbfNetwork): the
        terminal surface s = d + alpha sig(e)^beta (alpha, beta: PV rows row, row + 1), the
        network's output y on z (the errors written into z when ``errors``; otherwise the
        caller filled it), the switching term w, and v = y + k s + eta w (k, eta: PV rows
        row + 2, row + 3). Returns (s0, s1, s2, y0, y1, y2, v0, v1, v2, anyp)."""
        s0 = _surf(e0, d0, PV[row, 0, b], PV[row + 1, 0, b])
        s1 = _surf(e1, d1, PV[row, 1, b], PV[row + 1, 1, b])
        s2 = _surf(e2, d2, PV[row, 2, b], PV[row + 1, 2, b])
        if errors:
            z[0] = e0; z[1] = e1; z[2] = e2; z[3] = d0; z[4] = d1; z[5] = d2
        anyp = _basis(z, n_in, isc, unit, negk2, lin, const, nodes, phi)
        y0, y1, y2 = _output(anyp, W, b, phi, nodes)
        w0 = _sw(kind, s0, inv); w1 = _sw(kind, s1, inv); w2 = _sw(kind, s2, inv)
        v0 = y0 + PV[row + 2, 0, b] * s0 + PV[row + 3, 0, b] * w0
        v1 = y1 + PV[row + 2, 1, b] * s1 + PV[row + 3, 1, b] * w1
        v2 = y2 + PV[row + 2, 2, b] * s2 + PV[row + 3, 2, b] * w2
        return s0, s1, s2, y0, y1, y2, v0, v1, v2, anyp

    @njit(inline="always", **_opts)     # inlined into both kernels (numba IR)
    def att_law(PM, PV, b, Wa, za, phia, a_kind, a_errors, a_unit, a_isc, a_lin, a_const, dt_att,
                ph, th, ps, p, q, r, rd, pd, yd, yrate, f0, f1, f2, f3, f4, f5):
        """AttitudeTsmc.step (variant 'ann') for member b: command filter from (f0..f5), surface,
        network (Wa[:, :, b] adapted in place), torque limit. The one compiled copy of the law
        (chunk_kernel and the SITL's vehicle kernel call it). Returns (t0, t1, t2, s0, s1, s2,
        y0, y1, y2, fr, fr_d, fp, fp_d, fy, fy_d)."""
        PI = math.pi
        TWO_PI = 2.0 * math.pi
        a_nin = a_isc.shape[0]
        a_nodes = Wa.shape[0]
        a_inv = PM[21, b]; a_freeze = PM[22, b] != 0.0
        m00 = PM[23, b]; m01 = PM[24, b]; m10 = PM[25, b]; m11 = PM[26, b]
        negw2 = PM[27, b]; w_2 = PM[28, b]
        a_negk2 = PM[36, b]; a_gs = PM[37, b]; a_gdt = PM[38, b]; a_leak = PM[39, b]
        a_emod = PM[40, b]; a_active = PM[41, b] != 0.0; a_bound = PM[42, b]
        yd_u = f4 + ((yd - f4 + PI) % TWO_PI - PI)
        a_, b_ = f0 - rd, f1
        a_, b_ = m00 * a_ + m01 * b_, m10 * a_ + m11 * b_
        fr = a_ + rd; fr_d = b_; fr_dd = negw2 * a_ - w_2 * b_
        a_, b_ = f2 - pd, f3
        a_, b_ = m00 * a_ + m01 * b_, m10 * a_ + m11 * b_
        fp = a_ + pd; fp_d = b_; fp_dd = negw2 * a_ - w_2 * b_
        a_, b_ = f4 - yd_u, f5 - yrate
        a_, b_ = m00 * a_ + m01 * b_, m10 * a_ + m11 * b_
        fy = a_ + yd_u + yrate * dt_att; fy_d = b_ + yrate; fy_dd = negw2 * a_ - w_2 * b_
        e0 = ph - rd
        e1 = th - pd
        e2 = (ps - yd + PI) % TWO_PI - PI
        d0 = p - fr_d; d1 = q - fp_d; d2 = r - fy_d
        if not a_errors:
            za[0] = ph; za[1] = th; za[2] = ps; za[3] = p; za[4] = q; za[5] = r
            za[6] = rd; za[7] = pd; za[8] = yd; za[9] = fr_d; za[10] = fp_d; za[11] = fy_d
            za[12] = fr_dd; za[13] = fp_dd; za[14] = fy_dd
        s0, s1, s2, y0, y1, y2, v0, v1, v2, anyp = _tsmc_axes(
            PV, b, 7, e0, e1, e2, d0, d1, d2, za, a_errors, a_nin, a_isc[:, b], a_unit, a_negk2,
            a_lin[:, b], a_const[:, b], Wa, phia, a_nodes, a_kind, a_inv)
        t0 = PV[12, 0, b] * v0
        t1 = PV[12, 1, b] * v1
        t2 = PV[12, 2, b] * v2
        tsat = False
        tm0 = PV[11, 0, b]; tm1 = PV[11, 1, b]; tm2 = PV[11, 2, b]
        if t0 > tm0:
            t0 = tm0; tsat = True
        elif t0 < -tm0:
            t0 = -tm0; tsat = True
        if t1 > tm1:
            t1 = tm1; tsat = True
        elif t1 < -tm1:
            t1 = -tm1; tsat = True
        if t2 > tm2:
            t2 = tm2; tsat = True
        elif t2 < -tm2:
            t2 = -tm2; tsat = True
        if not (tsat and a_freeze):
            _update(Wa, b, phia, anyp, a_nodes, s0, s1, s2, a_active, a_gs, a_gdt,
                    a_leak, a_emod, a_bound)
        return (t0, t1, t2, s0, s1, s2, y0, y1, y2, fr, fr_d, fp, fp_d, fy, fy_d)

    @njit(inline="always", **_opts)
    def _clip(x, lo, hi):
        """(x clipped to [lo, hi], whether it was)."""
        if x < lo:
            return lo, True
        if x > hi:
            return hi, True
        return x, False

    @njit(inline="always", **_opts)     # inlined into both kernels (numba IR)
    def mix_rotors(thr, t0, t1, t2, kt, kt_l, ktau, lo, hi):
        """dynamics.mix: rotor commands clipped per rotor; returns (ut, uph, uth, ups, ob, rsat)."""
        aa = thr / kt
        bb = t0 / kt_l
        cc = t1 / kt_l
        dd = t2 / ktau
        w13 = 0.5 * (aa + dd)
        w24 = 0.5 * (aa - dd)
        r1 = 0.5 * (w13 + cc)
        r3 = 0.5 * (w13 - cc)
        r2 = 0.5 * (w24 + bb)
        r4 = 0.5 * (w24 - bb)
        r1, c1 = _clip(r1, lo, hi)
        r2, c2 = _clip(r2, lo, hi)
        r3, c3 = _clip(r3, lo, hi)
        r4, c4 = _clip(r4, lo, hi)
        rsat = c1 or c2 or c3 or c4
        if rsat:
            ut = kt * (r1 + r2 + r3 + r4)
            uph = kt_l * (r2 - r4)
            uth = kt_l * (r1 - r3)
            ups = ktau * (r1 - r2 + r3 - r4)
        else:
            ut = thr; uph = t0; uth = t1; ups = t2
        ob = r4 + r3 - r2 - r1
        return ut, uph, uth, ups, ob, rsat

    @njit(inline="always", **_opts)
    def _rk4_step(x, h6, k1, k2, k3, k4):
        """RK4's combination of the four stage slopes (h6 = h / 6)."""
        return x + h6 * (k1 + 2.0 * (k2 + k3) + k4)

    @njit(inline="always", **_opts)
    def _deriv(ph, th, ps, vx, vy, vz, p, q, r, C):
        """The right-hand side of eq. 1 at one RK4 stage (Rk4Plant's expressions): body-rate
        and velocity derivatives; C holds what the stages share."""
        a1, a2, a3, jro, kp, kq, kr, ijx, ijy, ijz, bp, bq, br, kx, ky, kz, ct, g, dx, dy, dz = C
        pd = (q * (r * a1 - jro) - kp * p * abs(p)) * ijx + bp
        qd = (p * (r * a2 - jro) - kq * q * abs(q)) * ijy + bq
        rd = (p * q * a3 - kr * r * abs(r)) * ijz + br
        cph, sph, cth, sth, cps, sps = math.cos(ph), math.sin(ph), math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
        ax = -kx * vx + (cph * cps * sth + sph * sps) * ct + dx
        ay = -ky * vy + (cph * sps * sth - sph * cps) * ct + dy
        az = -kz * vz + cph * cth * ct - g + dz
        return pd, qd, rd, ax, ay, az

    @njit(inline="always", **_opts)     # inlined into both kernels (numba IR)
    def rk4(PM, PV, b, px, py, pz, ph, th, ps, vx, vy, vz, p, q, r, ut, uph, uth, ups, ob,
            dx, dy, dz, dph, dth, dps, h, h2, h6):
        """Rk4Plant.step for member b (the same expressions in the same order; at most 30
        arguments, so that numba can inline it); returns the new state in the kernel's order
        (px, py, pz, ph, th, ps, vx, vy, vz, p, q, r)."""
        im = PM[0, b]; g = PM[1, b]; a1 = PM[2, b]; a2 = PM[3, b]; a3 = PM[4, b]; jr = PM[5, b]
        kx = -PV[0, 0, b]; ky = -PV[0, 1, b]; kz = -PV[0, 2, b]
        ijx = PV[1, 0, b]; ijy = PV[1, 1, b]; ijz = PV[1, 2, b]
        kp = PV[2, 0, b]; kq = PV[2, 1, b]; kr = PV[2, 2, b]
        ct = ut * im
        bp = uph * ijx + dph
        bq = uth * ijy + dth
        br = ups * ijz + dps
        jro = jr * ob
        C = (a1, a2, a3, jro, kp, kq, kr, ijx, ijy, ijz, bp, bq, br, kx, ky, kz, ct, g, dx, dy, dz)
        p1, q1, r1_ = p, q, r
        pd1, qd1, rd1, ax1, ay1, az1 = _deriv(ph, th, ps, vx, vy, vz, p1, q1, r1_, C)
        p2, q2, r2_ = p + h2 * pd1, q + h2 * qd1, r + h2 * rd1
        ph2, th2, ps2 = ph + h2 * p1, th + h2 * q1, ps + h2 * r1_
        vx2, vy2, vz2 = vx + h2 * ax1, vy + h2 * ay1, vz + h2 * az1
        pd2, qd2, rd2, ax2, ay2, az2 = _deriv(ph2, th2, ps2, vx2, vy2, vz2, p2, q2, r2_, C)
        p3, q3, r3_ = p + h2 * pd2, q + h2 * qd2, r + h2 * rd2
        ph3, th3, ps3 = ph + h2 * p2, th + h2 * q2, ps + h2 * r2_
        vx3, vy3, vz3 = vx + h2 * ax2, vy + h2 * ay2, vz + h2 * az2
        pd3, qd3, rd3, ax3, ay3, az3 = _deriv(ph3, th3, ps3, vx3, vy3, vz3, p3, q3, r3_, C)
        p4, q4, r4_ = p + h * pd3, q + h * qd3, r + h * rd3
        ph4, th4, ps4 = ph + h * p3, th + h * q3, ps + h * r3_
        vx4, vy4, vz4 = vx + h * ax3, vy + h * ay3, vz + h * az3
        pd4, qd4, rd4, ax4, ay4, az4 = _deriv(ph4, th4, ps4, vx4, vy4, vz4, p4, q4, r4_, C)
        px = _rk4_step(px, h6, vx, vx2, vx3, vx4)
        py = _rk4_step(py, h6, vy, vy2, vy3, vy4)
        pz = _rk4_step(pz, h6, vz, vz2, vz3, vz4)
        nvx = _rk4_step(vx, h6, ax1, ax2, ax3, ax4)
        nvy = _rk4_step(vy, h6, ay1, ay2, ay3, ay4)
        nvz = _rk4_step(vz, h6, az1, az2, az3, az4)
        nph = _rk4_step(ph, h6, p1, p2, p3, p4)
        nth = _rk4_step(th, h6, q1, q2, q3, q4)
        nps = _rk4_step(ps, h6, r1_, r2_, r3_, r4_)
        np_ = _rk4_step(p, h6, pd1, pd2, pd3, pd4)
        nq = _rk4_step(q, h6, qd1, qd2, qd3, qd4)
        nr = _rk4_step(r, h6, rd1, rd2, rd3, rd4)
        return px, py, pz, nph, nth, nps, nvx, nvy, nvz, np_, nq, nr

    @njit(**_opts)
    def chunk_kernel(k0, k1, dt, dt_pos, dt_att, pos_every, att_every, chk_every,
                     p_kind, a_kind, p_errors, a_errors, p_unit, a_unit,
                     PM, PV, p_isc, p_lin, p_const, a_isc, a_lin, a_const,
                     X, X0, Wp, Wa, F, U, CB, H, alive, k_end, XF,
                     REFP, REFC, SINT, DM, GST,
                     SC, PR, AR, WR, kp0, ka0, kc0, stream, MA, REFALL, start_s):
        """One chunk for every member. ``stream``: accumulate the metric sums in MA (rows as
        _MetricsSink's fields, see MA_ROWS) instead of filling the record buffers."""
        B = X.shape[1]
        p_nodes = Wp.shape[0]
        a_nodes = Wa.shape[0]
        p_nin = p_isc.shape[0]
        a_nin = a_isc.shape[0]
        R = CB.shape[0]
        L = H.shape[0]
        zp = np.empty(max(p_nin, 15))
        za = np.empty(max(a_nin, 15))
        phip = np.empty(p_nodes)
        phia = np.empty(a_nodes)
        PI = math.pi
        TWO_PI = 2.0 * math.pi
        h = dt
        h2 = 0.5 * h
        h6 = h / 6.0
        for b in range(B):
            # constants
            im = PM[0, b]; g = PM[1, b]; a1 = PM[2, b]; a2 = PM[3, b]; a3 = PM[4, b]; jr = PM[5, b]
            kt = PM[6, b]; kt_l = PM[7, b]; ktau = PM[8, b]; lo = PM[9, b]; hi = PM[10, b]
            p_inv = PM[11, b]; p_negm = PM[12, b]; p_g = PM[13, b]; p_tmin = PM[14, b]
            p_tmax = PM[15, b]; p_margin = PM[16, b]; p_use_margin = PM[17, b] != 0.0
            p_has_tilt = PM[18, b] != 0.0; p_tan_tilt = PM[19, b]; p_freeze = PM[20, b] != 0.0
            a_inv = PM[21, b]; a_freeze = PM[22, b] != 0.0
            m00 = PM[23, b]; m01 = PM[24, b]; m10 = PM[25, b]; m11 = PM[26, b]
            negw2 = PM[27, b]; w_2 = PM[28, b]
            p_negk2 = PM[29, b]; p_gs = PM[30, b]; p_gdt = PM[31, b]; p_leak = PM[32, b]
            p_emod = PM[33, b]; p_active = PM[34, b] != 0.0; p_bound = PM[35, b]
            a_negk2 = PM[36, b]; a_gs = PM[37, b]; a_gdt = PM[38, b]; a_leak = PM[39, b]
            a_emod = PM[40, b]; a_active = PM[41, b] != 0.0; a_bound = PM[42, b]
            n_link = int(PM[43, b]); n_tel = int(PM[44, b])
            hover_thrust = PM[45, b]; hover_yaw = PM[46, b]
            kx = -PV[0, 0, b]; ky = -PV[0, 1, b]; kz = -PV[0, 2, b]
            # disturbance rows of DM: active, scale, wind(3), pos amp(3), att amp(3), sin idx, gust idx
            d_active = DM[0, b] != 0.0; dscale = DM[1, b]
            wx = DM[2, b]; wy = DM[3, b]; wz = DM[4, b]
            pa0 = DM[5, b]; pa1 = DM[6, b]; pa2 = DM[7, b]
            aa0 = DM[8, b]; aa1 = DM[9, b]; aa2 = DM[10, b]
            pidx = int(DM[11, b]); aidx = int(DM[12, b]); gidx = int(DM[13, b])
            ijx = PV[1, 0, b]; ijy = PV[1, 1, b]; ijz = PV[1, 2, b]
            kp = PV[2, 0, b]; kq = PV[2, 1, b]; kr = PV[2, 2, b]
            tmx2 = p_tmax * p_tmax
            # state
            px = X[0, b]; py = X[1, b]; pz = X[2, b]
            ph = X[3, b]; th = X[4, b]; ps = X[5, b]
            vx = X[6, b]; vy = X[7, b]; vz = X[8, b]
            p = X[9, b]; q = X[10, b]; r = X[11, b]
            ut = U[0, b]; uph = U[1, b]; uth = U[2, b]; ups = U[3, b]; ob = U[4, b]
            is_alive = alive[b]
            for k in range(k0, k1):
                i = k - k0
                if not stream:
                    SC[b, i, 0] = px; SC[b, i, 1] = py; SC[b, i, 2] = pz
                    SC[b, i, 3] = ph; SC[b, i, 4] = th; SC[b, i, 5] = ps
                    SC[b, i, 6] = vx; SC[b, i, 7] = vy; SC[b, i, 8] = vz
                    SC[b, i, 9] = p; SC[b, i, 10] = q; SC[b, i, 11] = r
                elif is_alive:
                    tk = k * dt
                    ex = px - REFALL[k, 0]; ey = py - REFALL[k, 1]; ez = pz - REFALL[k, 2]
                    e3 = math.sqrt(ex * ex + ey * ey + ez * ez)
                    if tk >= start_s:
                        MA[0, b] += ex * ex; MA[1, b] += ey * ey; MA[2, b] += ez * ez
                        MA[3, b] += 1.0
                        if e3 > MA[4, b]:
                            MA[4, b] = e3
                    if not (e3 <= 0.05):
                        MA[5, b] = k
                    if not (e3 <= 0.10):
                        MA[6, b] = k
                    if not (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)
                            and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz)
                            and math.isfinite(ph) and math.isfinite(th) and math.isfinite(ps)
                            and math.isfinite(p) and math.isfinite(q) and math.isfinite(r)):
                        MA[8, b] = 1.0
                if L > 1:
                    hl = k % L
                    H[hl, 0, b] = px; H[hl, 1, b] = py; H[hl, 2, b] = pz
                    H[hl, 3, b] = ph; H[hl, 4, b] = th; H[hl, 5, b] = ps
                    H[hl, 6, b] = vx; H[hl, 7, b] = vy; H[hl, 8, b] = vz
                    H[hl, 9, b] = p; H[hl, 10, b] = q; H[hl, 11, b] = r
                # ---------------- position law
                if k % pos_every == 0:
                    ip = k // pos_every
                    if L > 1:
                        kk = k - n_tel
                        if kk < 0:
                            kk = 0
                        hl = kk % L
                        mx_ = H[hl, 0, b]; my_ = H[hl, 1, b]; mz_ = H[hl, 2, b]
                        mvx = H[hl, 6, b]; mvy = H[hl, 7, b]; mvz = H[hl, 8, b]
                    else:
                        mx_ = px; my_ = py; mz_ = pz; mvx = vx; mvy = vy; mvz = vz
                    rp0 = REFP[ip, 0]; rp1 = REFP[ip, 1]; rp2 = REFP[ip, 2]
                    rv0 = REFP[ip, 3]; rv1 = REFP[ip, 4]; rv2 = REFP[ip, 5]
                    yaw = REFP[ip, 9]; yaw_rate = REFP[ip, 10]
                    cy = REFP[ip, 11]; sy = REFP[ip, 12]
                    e0 = mx_ - rp0; e1 = my_ - rp1; e2 = mz_ - rp2
                    d0 = mvx - rv0; d1 = mvy - rv1; d2 = mvz - rv2
                    if not p_errors:
                        zp[0] = mx_; zp[1] = my_; zp[2] = mz_; zp[3] = mvx; zp[4] = mvy; zp[5] = mvz
                        for j in range(9):
                            zp[6 + j] = REFP[ip, j]
                    s0, s1, s2, y0, y1, y2, v0, v1, v2, anyp = _tsmc_axes(
                        PV, b, 3, e0, e1, e2, d0, d1, d2, zp, p_errors, p_nin, p_isc[:, b], p_unit,
                        p_negk2, p_lin[:, b], p_const[:, b], Wp, phip, p_nodes, p_kind, p_inv)
                    ux = p_negm * v0
                    uy = p_negm * v1
                    uz = p_negm * (v2 - p_g)
                    # limit_thrust_vector
                    sat = False
                    hh2 = ux * ux + uy * uy
                    vmax = p_tmax
                    if p_use_margin:
                        mm = math.sqrt(hh2)
                        if p_margin < mm:
                            mm = p_margin
                        t_ = tmx2 - mm * mm
                        vmax = math.sqrt(t_ if not (0.0 > t_) else 0.0)
                    if uz < p_tmin:
                        uz = p_tmin; sat = True
                    elif uz > vmax:
                        uz = vmax; sat = True
                    hmax2 = math.inf
                    if p_has_tilt:
                        t_ = uz * p_tan_tilt
                        hmax2 = t_ * t_
                    if p_tmax != math.inf:
                        rest = tmx2 - uz * uz
                        if rest < hmax2:
                            hmax2 = rest if rest > 0.0 else 0.0
                    if hh2 > hmax2:
                        f_ = math.sqrt(hmax2 / hh2)
                        ux *= f_
                        uy *= f_
                        sat = True
                    # eq. 6
                    utn = math.sqrt(ux * ux + uy * uy + uz * uz)
                    if utn <= 0.0:
                        roll = 0.0; pitch = 0.0; utn = 0.0
                    else:
                        a_ = (ux * sy - uy * cy) / utn
                        roll = math.asin(1.0 if a_ > 1.0 else (-1.0 if a_ < -1.0 else a_))
                        pitch = math.atan2(ux * cy + uy * sy, uz)
                    ring = ip % R
                    CB[ring, 0, b] = roll; CB[ring, 1, b] = pitch; CB[ring, 2, b] = yaw
                    CB[ring, 3, b] = utn; CB[ring, 4, b] = yaw_rate
                    ipr = (k - kp0) // pos_every
                    if stream:
                        if is_alive:
                            v_ = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
                            if v_ > MA[25, b]:
                                MA[25, b] = v_
                    else:
                      PR[b, ipr, 0] = roll; PR[b, ipr, 1] = pitch; PR[b, ipr, 2] = yaw; PR[b, ipr, 3] = utn
                      PR[b, ipr, 4] = s0; PR[b, ipr, 5] = s1; PR[b, ipr, 6] = s2
                      PR[b, ipr, 7] = y0; PR[b, ipr, 8] = y1; PR[b, ipr, 9] = y2
                      PR[b, ipr, 10] = 1.0 if sat else 0.0
                    if not (sat and p_freeze):
                        _update(Wp, b, phip, anyp, p_nodes, s0, s1, s2, p_active, p_gs, p_gdt,
                                p_leak, p_emod, p_bound)
                # ---------------- attitude law and mixer
                if k % att_every == 0:
                    j_ = k - n_link
                    if j_ >= 0:
                        ring = (j_ // pos_every) % R
                        rd = CB[ring, 0, b]; pd = CB[ring, 1, b]; yd = CB[ring, 2, b]
                        thr = CB[ring, 3, b]; yrate = CB[ring, 4, b]
                    else:
                        rd = 0.0; pd = 0.0; yd = hover_yaw; thr = hover_thrust; yrate = 0.0
                    if k == 0:
                        F[0, b] = rd; F[1, b] = 0.0; F[2, b] = pd; F[3, b] = 0.0; F[4, b] = yd; F[5, b] = 0.0
                    f0 = F[0, b]; f1 = F[1, b]; f2 = F[2, b]; f3 = F[3, b]; f4 = F[4, b]; f5 = F[5, b]
                    (t0, t1, t2, s0, s1, s2, y0, y1, y2, fr, fr_d, fp, fp_d, fy, fy_d) = att_law(
                        PM, PV, b, Wa, za, phia, a_kind, a_errors, a_unit, a_isc, a_lin, a_const, dt_att,
                        ph, th, ps, p, q, r, rd, pd, yd, yrate, f0, f1, f2, f3, f4, f5)
                    F[0, b] = fr; F[1, b] = fr_d; F[2, b] = fp; F[3, b] = fp_d; F[4, b] = fy; F[5, b] = fy_d
                    # mix
                    ut, uph, uth, ups, ob, rsat = mix_rotors(thr, t0, t1, t2, kt, kt_l, ktau, lo, hi)
                    ia = (k - ka0) // att_every
                    if stream:
                        if is_alive:
                            v_ = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
                            if v_ > MA[26, b]:
                                MA[26, b] = v_
                            tk = k * dt
                            if tk >= start_s:
                                MA[9, b] += (ph - rd) * (ph - rd)
                                MA[10, b] += (th - pd) * (th - pd)
                                MA[11, b] += 1.0
                                MA[23, b] += 1.0
                                if rsat:
                                    MA[24, b] += 1.0
                                if MA[20, b] != 0.0:
                                    MA[12, b] += abs(t0 - MA[16, b])
                                    MA[13, b] += abs(t1 - MA[17, b])
                                    MA[14, b] += abs(t2 - MA[18, b])
                                    MA[15, b] += abs(thr - MA[19, b])
                                else:
                                    MA[21, b] = tk
                                MA[16, b] = t0; MA[17, b] = t1; MA[18, b] = t2; MA[19, b] = thr
                                MA[20, b] = 1.0
                                MA[22, b] = tk
                    else:
                        AR[b, ia, 0] = rd; AR[b, ia, 1] = pd; AR[b, ia, 2] = yd; AR[b, ia, 3] = thr
                        AR[b, ia, 4] = t0; AR[b, ia, 5] = t1; AR[b, ia, 6] = t2
                        AR[b, ia, 7] = 1.0 if rsat else 0.0
                        AR[b, ia, 8] = s0; AR[b, ia, 9] = s1; AR[b, ia, 10] = s2
                        AR[b, ia, 11] = y0; AR[b, ia, 12] = y1; AR[b, ia, 13] = y2
                # ---------------- plant (Rk4Plant.step)
                # Disturbance.table: ((wind + sin * amp) + gust) * scale, held over the step
                if d_active:
                    sa = SINT[pidx, k]
                    sb = SINT[aidx, k]
                    dx = wx + sa * pa0
                    dy = wy + sa * pa1
                    dz = wz + sa * pa2
                    if gidx >= 0:
                        dx += GST[gidx, i, 0]
                        dy += GST[gidx, i, 1]
                        dz += GST[gidx, i, 2]
                    dx *= dscale; dy *= dscale; dz *= dscale
                    dph = sb * aa0 * dscale
                    dth = sb * aa1 * dscale
                    dps = sb * aa2 * dscale
                else:
                    dx = 0.0; dy = 0.0; dz = 0.0; dph = 0.0; dth = 0.0; dps = 0.0
                if stream and is_alive:      # the true tilt of state k (same cosines)
                    c_ = math.cos(ph) * math.cos(th)
                    tl = math.acos(1.0 if c_ > 1.0 else (-1.0 if c_ < -1.0 else c_))
                    if tl > MA[7, b]:
                        MA[7, b] = tl
                px, py, pz, ph, th, ps, vx, vy, vz, p, q, r = rk4(
                    PM, PV, b, px, py, pz, ph, th, ps, vx, vy, vz, p, q, r, ut, uph, uth, ups, ob,
                    dx, dy, dz, dph, dth, dps, h, h2, h6)
                # ---------------- weights record and divergence check
                if k % chk_every == 0:
                    ic = (k - kc0) // chk_every
                    if not stream:
                        WR[b, ic, 0] = _wnorm(Wp, b, p_nodes)
                        WR[b, ic, 1] = _wnorm(Wa, b, a_nodes)
                    ic_all = k // chk_every
                    ex = px - REFC[ic_all, 0]
                    ey = py - REFC[ic_all, 1]
                    ez = pz - REFC[ic_all, 2]
                    e2_ = ex * ex + ey * ey + ez * ez
                    fin = (math.isfinite(px) and math.isfinite(py) and math.isfinite(pz)
                           and math.isfinite(vx) and math.isfinite(vy) and math.isfinite(vz)
                           and math.isfinite(ph) and math.isfinite(th) and math.isfinite(ps)
                           and math.isfinite(p) and math.isfinite(q) and math.isfinite(r))
                    if is_alive and (not (e2_ <= 100.0) or not (math.cos(ph) * math.cos(th) >= 0.0) or not fin):
                        k_end[b] = k + 1
                        XF[0, b] = px; XF[1, b] = py; XF[2, b] = pz
                        XF[3, b] = ph; XF[4, b] = th; XF[5, b] = ps
                        XF[6, b] = vx; XF[7, b] = vy; XF[8, b] = vz
                        XF[9, b] = p; XF[10, b] = q; XF[11, b] = r
                        is_alive = False
                        alive[b] = False
                        px = X0[0, b]; py = X0[1, b]; pz = X0[2, b]
                        ph = X0[3, b]; th = X0[4, b]; ps = X0[5, b]
                        vx = X0[6, b]; vy = X0[7, b]; vz = X0[8, b]
                        p = X0[9, b]; q = X0[10, b]; r = X0[11, b]
                        for j in range(p_nodes):
                            Wp[j, 0, b] = 0.0; Wp[j, 1, b] = 0.0; Wp[j, 2, b] = 0.0
                        for j in range(a_nodes):
                            Wa[j, 0, b] = 0.0; Wa[j, 1, b] = 0.0; Wa[j, 2, b] = 0.0
            X[0, b] = px; X[1, b] = py; X[2, b] = pz
            X[3, b] = ph; X[4, b] = th; X[5, b] = ps
            X[6, b] = vx; X[7, b] = vy; X[8, b] = vz
            X[9, b] = p; X[10, b] = q; X[11, b] = r
            U[0, b] = ut; U[1, b] = uph; U[2, b] = uth; U[3, b] = ups; U[4, b] = ob
