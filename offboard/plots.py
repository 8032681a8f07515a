"""The paper's figures as PNG (optional: needs matplotlib, ``pip install '.[plot]'``).

Fig. 2/3: RBF weight norms of the position/attitude networks; Fig. 4: position against its
reference; Fig. 5: attitude against its reference; Fig. 6: the 3-D trajectory. Plotting is
offline: it reads a finished trace, never runs inside a loop.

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


def figures(data: dict, out: Path, title: str = "") -> list[str]:
    plt = _plt()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    t = data["t"]
    pos, ref = data["pos"], data["pos_ref"]
    if "w_t" in data:
        for key, name, fig_no in (("pos_w_norm", "position", 2), ("att_w_norm", "attitude", 3)):
            if key in data and data[key] is not None:
                fig, ax = plt.subplots(figsize=(7, 3))
                ax.plot(data["w_t"], data[key])
                ax.set_xlabel("t [s]")
                ax.set_ylabel(r"$\|\hat W\|_F$")
                ax.set_title(f"Fig. {fig_no}: RBF weights, {name} network {title}".strip())
                ax.grid(True, alpha=0.3)
                fname = f"fig{fig_no}_weights_{name}.png"
                fig.tight_layout()
                fig.savefig(out / fname, dpi=110)
                plt.close(fig)
                written.append(fname)
    fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
    for i, lab in enumerate("xyz"):
        axs[i].plot(t, ref[:, i], "k--", lw=1, label="reference")
        axs[i].plot(t, pos[:, i], lw=1, label="vehicle")
        axs[i].set_ylabel(f"{lab} [m]")
        axs[i].grid(True, alpha=0.3)
    axs[0].legend(loc="best")
    axs[0].set_title(f"Fig. 4: position (ENU) {title}".strip())
    axs[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(out / "fig4_position.png", dpi=110)
    plt.close(fig)
    written.append("fig4_position.png")
    if "att" in data and data.get("att") is not None:
        at = data.get("att_t", t)
        fig, axs = plt.subplots(3, 1, figsize=(7, 6), sharex=True)
        for i, lab in enumerate(("roll", "pitch", "yaw")):
            if data.get("att_ref") is not None:
                axs[i].plot(at, data["att_ref"][:, i], "k--", lw=1, label="reference")
            axs[i].plot(at, data["att"][:, i], lw=1, label="vehicle")
            axs[i].set_ylabel(f"{lab} [rad]")
            axs[i].grid(True, alpha=0.3)
        axs[0].legend(loc="best")
        axs[0].set_title(f"Fig. 5: attitude (paper Euler angles) {title}".strip())
        axs[-1].set_xlabel("t [s]")
        fig.tight_layout()
        fig.savefig(out / "fig5_attitude.png", dpi=110)
        plt.close(fig)
        written.append("fig5_attitude.png")
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], "k--", lw=1, label="reference")
    ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], lw=1, label="vehicle")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="best")
    ax.set_title(f"Fig. 6: 3-D trajectory {title}".strip())
    fig.tight_layout()
    fig.savefig(out / "fig6_trajectory_3d.png", dpi=110)
    plt.close(fig)
    written.append("fig6_trajectory_3d.png")
    return written


def figures_from_sim(trace: dict, out: Path, title: str = "") -> list[str]:
    """Figures from a :func:`offline_sim.sim.run` trace."""
    st = trace["state"]
    data = {"t": trace["t"], "pos": st[:, 0:3], "pos_ref": trace["pos_ref"]}
    if "att_t" in trace:
        data.update(att_t=trace["att_t"], att=st[trace["att_state_idx"], 6:9], att_ref=trace["att_ref"])
    if "w_t" in trace:
        data.update(w_t=trace["w_t"], pos_w_norm=trace["pos_w_norm"], att_w_norm=trace["att_w_norm"])
    return figures(data, out, title)
