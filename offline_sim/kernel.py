"""The batched simulator's inner loop: one chunk of one member, a plain function that calls
the laws of offboard.control and plant_sitl.dynamics (STYLE 16).

:func:`member_chunk` is sim.py's closed loop in the kernel's array layout: the position law
(``position_tsmc``) on the delayed state, the link delay ring, the attitude law
(``attitude_tsmc``), the mixer (``mix_rotors``), the disturbance and the RK4 step
(``rk4_step``), the divergence check, and the records or streaming metric sums. :func:`chunk`
returns it compiled by numba when numba is installed (``offboard.control.compile.kernel``);
without numba (or with NUMBA_DISABLE_JIT=1) CPython runs the same function, exact but slow.
Setup, disturbance tables, the trajectory table and the sinks stay in :mod:`offline_sim.batch`.

Array layout (per member): state X (12,) as sim.py's; weights W (3, nodes),
one row per output axis; command ring CB (R, 5); state history H (L, 12).
"""

from __future__ import annotations

import functools
import math

from offboard.control.attitude import attitude_tsmc, filter_start
from offboard.control.compile import kernel, law
from offboard.control.position import position_tsmc
from offboard.control.rbf import rbf_norm
from plant_sitl.disturbance import gauss_markov
from plant_sitl.dynamics import mix_rotors, rk4_step, tilt_rad

# rows of the streaming-metric accumulator MA (27,)
MA_ROWS = ("sq_x", "sq_y", "sq_z", "cnt", "emax", "last5", "last10", "tilt", "nonfinite",
           "att_sq_r", "att_sq_p", "att_cnt", "tv_r", "tv_p", "tv_y", "thr_tv", "prev_r", "prev_p",
           "prev_y", "prev_thr", "has_prev", "t_first", "t_last", "n_ctrl", "sat_cnt", "nn_pos", "nn_att")


@law
def finite12(x) -> bool:
    """Every one of the 12 state components is finite."""
    for i in range(12):
        if not math.isfinite(x[i]):
            return False
    return True


def member_chunk(k0, k1, dt, dt_pos, dt_att, pos_every, att_every, chk_every,
                 pg, ag, fm, pc, geo, n_link, n_tel, hover_thrust, hover_yaw, dm,
                 sin_p, sin_a, gust, X, X0, Wp, Wa, F, U, CB, H, flags, XF, REFP, REFC,
                 SC, PR, AR, WR, kp0, ka0, kc0, stream, MA, REFALL, start_s, zp, phip, za, phia):
    """Steps k0..k1-1 of one member. ``flags`` = [alive, k_end]; dm = disturbance (active,
    scale, wind x3, pos amplitude x3, att amplitude x3); ``stream``: accumulate the metric sums
    in MA instead of filling the record buffers SC, PR, AR, WR."""
    R = CB.shape[0]
    L = H.shape[0]
    d_active = dm[0] != 0.0
    has_gust = gust.shape[0] > 0
    x = (X[0], X[1], X[2], X[3], X[4], X[5], X[6], X[7], X[8], X[9], X[10], X[11])
    u = (U[0], U[1], U[2], U[3], U[4])
    is_alive = flags[0] != 0
    for k in range(k0, k1):
        i = k - k0
        if not stream:
            for j in range(12):
                SC[i, j] = x[j]
        elif is_alive:
            ex = x[0] - REFALL[k, 0]; ey = x[1] - REFALL[k, 1]; ez = x[2] - REFALL[k, 2]
            e3 = math.sqrt(ex * ex + ey * ey + ez * ez)
            if k * dt >= start_s:
                MA[0] += ex * ex; MA[1] += ey * ey; MA[2] += ez * ez
                MA[3] += 1.0
                if e3 > MA[4]:
                    MA[4] = e3
            if not (e3 <= 0.05):
                MA[5] = k
            if not (e3 <= 0.10):
                MA[6] = k
            if not finite12(x):
                MA[8] = 1.0
        if L > 1:
            for j in range(12):
                H[k % L, j] = x[j]
        ph, th, ps, p, q, r = x[6], x[7], x[8], x[9], x[10], x[11]
        # ---------------- position law, on the state of n_tel steps ago
        if k % pos_every == 0:
            ip = k // pos_every
            if L > 1:
                kk = k - n_tel
                m = H[(kk if kk > 0 else 0) % L]
                mx, my, mz, mvx, mvy, mvz = m[0], m[1], m[2], m[3], m[4], m[5]
            else:
                mx, my, mz, mvx, mvy, mvz = x[0], x[1], x[2], x[3], x[4], x[5]
            yaw = REFP[ip, 9]
            yaw_rate = REFP[ip, 10]
            (roll, pitch, ut, s0, s1, s2, y0, y1, y2, sat, _) = position_tsmc(
                pg, Wp[0], Wp[1], Wp[2], zp, phip, mx, my, mz, mvx, mvy, mvz,
                REFP[ip, 0], REFP[ip, 1], REFP[ip, 2], REFP[ip, 3], REFP[ip, 4], REFP[ip, 5],
                REFP[ip, 6], REFP[ip, 7], REFP[ip, 8], yaw, dt_pos, True)
            ring = ip % R
            CB[ring, 0] = roll; CB[ring, 1] = pitch; CB[ring, 2] = yaw; CB[ring, 3] = ut
            CB[ring, 4] = yaw_rate
            if stream:
                if is_alive:
                    v = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
                    if v > MA[25]:
                        MA[25] = v
            else:
                row = (roll, pitch, yaw, ut, s0, s1, s2, y0, y1, y2, 1.0 if sat else 0.0)
                j0 = (k - kp0) // pos_every
                for j in range(11):
                    PR[j0, j] = row[j]
        # ---------------- attitude law and mixer, on the command of n_link steps ago
        if k % att_every == 0:
            jl = k - n_link
            if jl >= 0:
                ring = (jl // pos_every) % R
                rd = CB[ring, 0]; pd = CB[ring, 1]; yd = CB[ring, 2]; thr = CB[ring, 3]; yrate = CB[ring, 4]
            else:
                rd = 0.0; pd = 0.0; yd = hover_yaw; thr = hover_thrust; yrate = 0.0
            if k == 0:
                F[0], F[1], F[2], F[3], F[4], F[5] = filter_start(rd, pd, yd)
            (t0, t1, t2, s0, s1, s2, y0, y1, y2, _, _, F[0], F[1], F[2], F[3], F[4], F[5]) = attitude_tsmc(
                ag, Wa[0], Wa[1], Wa[2], za, phia, fm, ph, th, ps, p, q, r, rd, pd, yd, yrate,
                F[0], F[1], F[2], F[3], F[4], F[5], dt_att, True)
            u0, u1, u2, u3, u4, rsat = mix_rotors(geo, thr, t0, t1, t2)
            u = (u0, u1, u2, u3, u4)
            if stream:
                if is_alive:
                    v = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
                    if v > MA[26]:
                        MA[26] = v
                    tk = k * dt
                    if tk >= start_s:
                        MA[9] += (ph - rd) * (ph - rd)
                        MA[10] += (th - pd) * (th - pd)
                        MA[11] += 1.0
                        MA[23] += 1.0
                        if rsat:
                            MA[24] += 1.0
                        if MA[20] != 0.0:
                            MA[12] += abs(t0 - MA[16])
                            MA[13] += abs(t1 - MA[17])
                            MA[14] += abs(t2 - MA[18])
                            MA[15] += abs(thr - MA[19])
                        else:
                            MA[21] = tk
                        MA[16] = t0; MA[17] = t1; MA[18] = t2; MA[19] = thr
                        MA[20] = 1.0
                        MA[22] = tk
            else:
                row = (rd, pd, yd, thr, t0, t1, t2, 1.0 if rsat else 0.0, s0, s1, s2, y0, y1, y2)
                j0 = (k - ka0) // att_every
                for j in range(14):
                    AR[j0, j] = row[j]
        # ---------------- plant: Disturbance.table ((wind + sin amp) + gust) scale, held
        if d_active:
            sa = sin_p[k]
            sb = sin_a[k]
            dx = dm[2] + sa * dm[5]
            dy = dm[3] + sa * dm[6]
            dz = dm[4] + sa * dm[7]
            if has_gust:
                dx += gust[i, 0]
                dy += gust[i, 1]
                dz += gust[i, 2]
            sc = dm[1]
            d = (dx * sc, dy * sc, dz * sc, sb * dm[8] * sc, sb * dm[9] * sc, sb * dm[10] * sc)
        else:
            d = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if stream and is_alive:      # the true tilt of state k
            tl = tilt_rad(ph, th)
            if tl > MA[7]:
                MA[7] = tl
        x = rk4_step(pc, dt, x, u, d)
        # ---------------- weights record and divergence check (every 10 ms, as sim.py)
        if k % chk_every == 0:
            if not stream:
                j0 = (k - kc0) // chk_every
                WR[j0, 0] = rbf_norm(Wp[0], Wp[1], Wp[2], Wp.shape[1])
                WR[j0, 1] = rbf_norm(Wa[0], Wa[1], Wa[2], Wa.shape[1])
            ic = k // chk_every
            ex = x[0] - REFC[ic, 0]
            ey = x[1] - REFC[ic, 1]
            ez = x[2] - REFC[ic, 2]
            e2 = ex * ex + ey * ey + ez * ez
            if is_alive and (not (e2 <= 100.0) or not (math.cos(x[6]) * math.cos(x[7]) >= 0.0)
                             or not finite12(x)):
                flags[1] = k + 1
                for j in range(12):
                    XF[j] = x[j]
                is_alive = False
                flags[0] = 0
                # park the member (its trace has ended): a benign state, zero weights
                x = (X0[0], X0[1], X0[2], X0[3], X0[4], X0[5], X0[6], X0[7], X0[8], X0[9], X0[10], X0[11])
                Wp[:, :] = 0.0
                Wa[:, :] = 0.0
    for j in range(12):
        X[j] = x[j]
    for j in range(5):
        U[j] = u[j]


@functools.cache
def chunk():
    """:func:`member_chunk`, compiled when numba is there (the first call compiles or loads
    it from numba's cache)."""
    return kernel(member_chunk)


@functools.cache
def gusts():
    """The gusts' recursion (plant_sitl.disturbance.gauss_markov) compiled for the batch's
    members with gusts (compiled on first use; itself when numba is missing or disabled)."""
    return kernel(gauss_markov)
