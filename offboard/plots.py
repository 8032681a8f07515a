"""The paper's figures as PNG (optional: needs matplotlib, ``pip install '.[plot]'``).

Fig. 2/3: RBF weight norms of the position/attitude networks; Fig. 4: position against its
reference; Fig. 5: attitude against its reference; Fig. 6: the 3-D trajectory; Fig. 7
(:func:`error_figure`): the tracking errors over time, position per axis and norm (log scale,
so a tenth of a millimetre and ten centimetres are both readable) and attitude, from
telemetry and, beside it, ground truth when the SITL wrote it. Plotting is offline: it reads
a finished trace, never runs inside a loop.

The input is a dict of arrays (the sim trace, or the daemon's trace converted to the same
keys): ``t``, ``pos`` (N x 3), ``pos_ref`` (N x 3); optionally ``att_t``, ``att`` (M x 3),
``att_ref`` (M x 3); ``w_t``, ``pos_w_norm``, ``att_w_norm``. Paper frame (ENU), SI units.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(plt, fig, out: Path, fname: str) -> str:
    fig.tight_layout()
    fig.savefig(out / fname, dpi=110)
    plt.close(fig)
    return fname


def _against_reference(plt, t, value, ref, names, unit: str, title: str):
    """Three stacked axes: each column of ``value`` (solid) over ``ref``'s (dashed, if any)."""
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, name in enumerate(names):
        if ref is not None:
            axs[i].plot(t, ref[:, i], "k--", lw=1, label="reference")
        axs[i].plot(t, value[:, i], lw=1, label="vehicle")
        axs[i].set_ylabel(f"{name} [{unit}]")
        axs[i].grid(True, alpha=0.3)
    axs[0].legend(loc="best")
    axs[0].set_title(title)
    axs[-1].set_xlabel("t [s]")
    return fig


def figures(data: dict, out: Path, title: str = "") -> list[str]:
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    t = data["t"]
    pos, ref = data["pos"], data["pos_ref"]
    if "w_t" in data:
        for key, name, fig_no in (("pos_w_norm", "position", 2), ("att_w_norm", "attitude", 3)):
            if data.get(key) is not None:
                fig, ax = plt.subplots(figsize=(7, 3))
                ax.plot(data["w_t"], data[key])
                ax.set_xlabel("t [s]")
                ax.set_ylabel(r"$\|\hat W\|_F$")
                ax.set_title(f"Fig. {fig_no}: RBF weights, {name} network {title}".strip())
                ax.grid(True, alpha=0.3)
                written.append(_save(plt, fig, out, f"fig{fig_no}_weights_{name}.png"))
    fig = _against_reference(plt, t, pos, ref, "xyz", "m",
                             f"Fig. 4: position (ENU) {title}".strip())
    written.append(_save(plt, fig, out, "fig4_position.png"))
    if data.get("att") is not None:
        fig = _against_reference(plt, data.get("att_t", t), data["att"], data.get("att_ref"),
                                 ("roll", "pitch", "yaw"), "rad",
                                 f"Fig. 5: attitude (paper Euler angles) {title}".strip())
        written.append(_save(plt, fig, out, "fig5_attitude.png"))
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="reference")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], lw=1, label="vehicle")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="best")
    ax.set_title(f"Fig. 6: 3-D trajectory {title}".strip())
    written.append(_save(plt, fig, out, "fig6_trajectory_3d.png"))
    return written


def figures_from_sim(trace: dict, out: Path, title: str = "") -> list[str]:
    """Figures from a :func:`offline_sim.sim.run` trace."""
    st = trace["state"]
    data = {"t": trace["t"], "pos": st[:, 0:3], "pos_ref": trace["pos_ref"]}
    att_err = None
    if "att_t" in trace:
        att = st[trace["att_state_idx"], 6:9]
        data.update(att_t=trace["att_t"], att=att, att_ref=trace["att_ref"])
        att_err = wrap_angle(att - trace["att_ref"])
    if "w_t" in trace:
        data.update(w_t=trace["w_t"], pos_w_norm=trace["pos_w_norm"], att_w_norm=trace["att_w_norm"])
    written = figures(data, out, title)
    series = [ErrorSeries("simulation (ground truth)", trace["t"], st[:, 0:3] - trace["pos_ref"],
                          trace.get("att_t"), att_err)]
    return written + error_figure(series, out, title=title)


ERROR_FIGURE = "fig7_tracking_error.png"


def wrap_angle(a):
    """Angles (rad) wrapped to [-pi, pi)."""
    return (np.asarray(a, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


class ErrorSeries:
    """One source of tracking errors: ``t`` (s), ``pos_err`` (N x 3, m, vehicle minus
    reference, ENU), optionally ``att_t`` and ``att_err`` (M x 3: roll, pitch, yaw, rad)."""

    def __init__(self, label: str, t, pos_err, att_t=None, att_err=None):
        self.label = label
        self.t = np.asarray(t, dtype=float)
        self.pos_err = np.asarray(pos_err, dtype=float).reshape(-1, 3)
        self.att_t = None if att_t is None else np.asarray(att_t, dtype=float)
        self.att_err = None if att_err is None else np.asarray(att_err, dtype=float).reshape(-1, 3)


def error_figure(series: list, out: Path, *, title: str = "", spans=(), bound_m=None,
                 t_range=None) -> list[str]:
    """Fig. 7: position error per axis (mm) and its norm (m, log scale), attitude error (deg)
    over time, one line style per source (``series``: :class:`ErrorSeries`, the first drawn
    solid, the others dashed). ``spans``: (name, t0, t1) shaded phases; ``bound_m``: the
    tracking bound drawn on the norm; ``t_range``: the x axis (default: the data's).
    The PNG's Description names the sources and the x range (for tests and tools)."""
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    series = [s for s in series if len(s.t)]
    if not series:
        return []
    fig, axs = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    colours = ("tab:red", "tab:green", "tab:blue")
    for k, s in enumerate(series):
        ls = "-" if k == 0 else "--"
        for i, lab in enumerate("xyz"):
            axs[0].plot(s.t, s.pos_err[:, i] * 1e3, ls, color=colours[i], lw=0.9,
                        label=f"{lab} ({s.label})")
        norm = np.linalg.norm(s.pos_err, axis=1)
        axs[1].semilogy(s.t, np.maximum(norm, 1e-7), ls, color="k" if k == 0 else "tab:purple",
                        lw=0.9, label=f"|e| ({s.label})")
        if s.att_err is not None and s.att_t is not None and len(s.att_t):
            for i, lab in enumerate(("roll", "pitch", "yaw")):
                axs[2].plot(s.att_t, np.degrees(s.att_err[:, i]), ls, color=colours[i], lw=0.9,
                            label=f"{lab} ({s.label})")
    if bound_m is not None:
        axs[1].axhline(bound_m, color="tab:orange", lw=1, ls=":", label=f"bound {bound_m:g} m")
    shades = ("#f2f2f2", "#e0ecf8", "#f8ecd8", "#e8f5e0", "#f5e0e0")
    for j, (name, a, b) in enumerate(spans):
        for ax in axs:
            ax.axvspan(a, b, color=shades[j % len(shades)], zorder=0)
        axs[0].text(a, 1.0, f" {name}", transform=axs[0].get_xaxis_transform(), va="bottom",
                    fontsize=7)
    axs[0].set_ylabel("position error [mm]")
    axs[1].set_ylabel("|position error| [m]")
    axs[2].set_ylabel("attitude error [deg]")
    axs[-1].set_xlabel("t [s] (vehicle time since the tracking start)")
    for ax in axs:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=6, ncol=2)
    if t_range is None:
        t_range = (min(float(s.t[0]) for s in series), max(float(s.t[-1]) for s in series))
    axs[-1].set_xlim(*t_range)
    fig.suptitle(f"Fig. 7: tracking error {title}".strip(), y=0.995)
    fig.tight_layout()
    desc = (f"series: {'; '.join(s.label for s in series)}; "
            f"t: {t_range[0]:.3f} .. {t_range[1]:.3f} s")
    fig.savefig(out / ERROR_FIGURE, dpi=110, metadata={"Description": desc})
    plt.close(fig)
    return [ERROR_FIGURE]
