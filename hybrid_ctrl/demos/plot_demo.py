"""A trial's joint and tactile trajectories as a PNG (the paper's Fig. 3, bottom row).

Top: the 16 measured joint angles (commanded dashed), coloured by finger. Middle: the total
normal force of each skin segment (finger x segment, palm as one), from the tactile normal
readings. Bottom: every taxel's normal reading over time (an image, taxels in layout order).
Everything is read from the file alone (taxel fingers/segments under /layout).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learned_prior.demos import DemoFormatError, open_demos

FINGER_COLOURS = {"index": "tab:blue", "middle": "tab:orange", "ring": "tab:green", "thumb": "tab:red",
                  "palm": "tab:purple"}


def resolve_trial(demos, key: str) -> str:
    """A trial id ("sponge/0003") or an index into the sorted ids ("0", "-1")."""
    if key in demos.ids:
        return key
    try:
        return demos.ids[int(key)]
    except (ValueError, IndexError):
        raise DemoFormatError(demos.path, f"no trial {key!r}; {len(demos)} trial(s): "
                                          f"{', '.join(demos.ids[:8])}{' ...' if len(demos) > 8 else ''}") from None


def plot_trial(path, key: str, out) -> Path:
    import matplotlib  # heavy, and only the plot needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    demos = open_demos(path)
    trial = demos[resolve_trial(demos, key)]
    geometry = demos.header.geometry
    fingers, segments = np.asarray(geometry["fingers"]), np.asarray(geometry["segments"])
    t = trial.time
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True, gridspec_kw={"height_ratios": [2, 2, 1.5]})
    for j in range(16):
        colour = FINGER_COLOURS[("index", "middle", "ring", "thumb")[j // 4]]
        axes[0].plot(t, trial.q_measured[:, j], color=colour, lw=1, label=None if j % 4 else
                     ("index", "middle", "ring", "thumb")[j // 4])
        axes[0].plot(t, trial.q_commanded[:, j], color=colour, lw=0.6, ls="--", alpha=0.6)
    axes[0].set_ylabel("joint angle (rad)")
    axes[0].legend(loc="upper left", fontsize=8, ncol=4)
    normal = trial.tactile[:, :, 2]
    for finger in FINGER_COLOURS:
        for segment, style in zip(("DP", "MP", "PP2", "PP1", "palm"), ("-", "--", "-.", ":", "-")):
            mask = (fingers == finger) & (segments == segment)
            if mask.any():
                axes[1].plot(t, normal[:, mask].sum(1), color=FINGER_COLOURS[finger], ls=style, lw=1,
                             label=f"{finger} {segment}" if finger != "palm" else "palm")
    axes[1].set_ylabel("segment normal force (N)")
    axes[1].legend(loc="upper left", fontsize=6, ncol=6)
    touched = normal[normal > 0]
    vmax = float(np.percentile(touched, 99)) if touched.size else 1.0  # a few spikes do not wash it out
    image = axes[2].imshow(normal.T, aspect="auto", origin="lower", cmap="viridis", interpolation="nearest",
                           extent=(t[0], t[-1], -0.5, normal.shape[1] - 0.5), vmin=0.0, vmax=max(vmax, 1e-6))
    fig.colorbar(image, cax=axes[2].inset_axes([1.005, 0.0, 0.012, 1.0]), label="N")
    axes[2].set_xlim(t[0], t[-1])
    axes[2].set_ylabel("taxel")
    axes[2].set_xlabel("time (s)")
    a = trial.attrs
    fig.suptitle(f"{trial.id}  ({a.get('label_class', '')}, success={a.get('success')}, "
                 f"source {a.get('source', '?')})", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
