"""Plot the collapse diagnostics of training runs (`--diag FILE.jsonl`) side by side.

    python models/train/plot_diag.py [--softmax | --sign | --gate [--ramp FROM TO] | --head] OUT.png RUN.jsonl[=LABEL] ...

One column per run: the loss, the fraction of g cells saturated at -1 and at +1 and with an
exactly zero tanh gradient, the mean pre-tanh activation, and the total gradient norm.
--softmax plots the spatial softmax's side instead (imitation runs): the loss, the softmax's
normalised entropy, the batch's |f - target| (logged, never trained on with --aux-f 0) and
the gradient norm of the trunk's last 1x1 convolution. --sign plots which way the map marks
the target (imitation runs logged with f_corr_x/y and g_skew): the loss, g's spatial mean, the
batch's correlation of f with the target per axis (logged only) and g's skewness over the cells.
--gate plots the score map's arrival against g's contrast (imitation runs): the loss, the
pre-tanh map's spread (the batch's, and each map's over its own cells where logged as map_sd,
what --score-gate reads), the score map's factor and the batch's |f - target|; a run logged
before the factor was (no map_sd either) is drawn with the ungated warm-up given as
`--ramp FROM TO` (dashed).
--head plots whether the trunk learns under a regression head (Table I's FC and conv rows):
the position loss, the pre-tanh map's spread over the cells (g's contrast, what the head can
read), the gradient norm of the trunk's first convolution and of the whole network.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def plot_sign(ax, step, rows) -> None:
    ax[1].plot(step, [r.get("g_mean", 0) for r in rows])
    ax[1].axhline(0, color="0.7", lw=0.5)
    ax[1].set_ylim(-1.05, 1.05)
    ax[2].plot(step, [r.get("f_corr_x", 0) for r in rows], label="x")
    ax[2].plot(step, [r.get("f_corr_y", 0) for r in rows], label="y")
    ax[2].axhline(0, color="0.7", lw=0.5)
    ax[2].set_ylim(-1.05, 1.05)
    ax[3].plot(step, [r.get("g_skew", 0) for r in rows])
    ax[3].axhline(0, color="0.7", lw=0.5)
    ax[3].set_xlabel("step")


def plot_gate(ax, step, rows, ramp: tuple[int, int] | None) -> None:
    ax[1].semilogy(step, [max(r.get("pre_std", 0), 1e-6) for r in rows], label="batch")
    if any("map_sd" in r for r in rows):
        ax[1].semilogy(step, [max(r.get("map_sd", 0), 1e-6) for r in rows], label="per map")
    if any("score_factor" in r for r in rows):
        ax[2].plot(step, [r.get("score_factor", 0) for r in rows])
    elif ramp is not None:
        lo, hi = ramp
        ax[2].plot(step, [min(1.0, max(0.0, (s - lo) / (hi - lo))) for s in step], "--")
    ax[2].set_ylim(-0.05, 1.05)
    ax[3].plot(step, [r.get("f_err", 0) for r in rows])
    ax[3].set_xlabel("step")


def plot_head(ax, step, rows) -> None:
    ax[1].semilogy(step, [max(r.get("pre_std", 0), 1e-6) for r in rows])
    ax[2].semilogy(step, [max(r.get("grad_0", 0), 1e-20) for r in rows])
    ax[3].semilogy(step, [max(r["grad_total"], 1e-20) for r in rows])
    ax[3].set_xlabel("step")


def main() -> int:
    args = sys.argv[1:]
    if {"-h", "--help"} & set(args):
        print(__doc__)
        return 0
    mode = args[0] if args and args[0] in ("--softmax", "--sign", "--gate", "--head") else ""
    softmax, sign, gate, head = (mode == m for m in ("--softmax", "--sign", "--gate", "--head"))
    args = args[1:] if mode else args
    ramp = None
    if gate and args[:1] == ["--ramp"]:
        ramp, args = (int(args[1]), int(args[2])), args[3:]
    if len(args) < 2:
        print(__doc__)
        return 2
    out, runs = Path(args[0]), args[1:]
    fig, axes = plt.subplots(4, len(runs), figsize=(3.2 * len(runs), 9), sharex=True, squeeze=False)
    for col, spec in enumerate(runs):
        path, _, label = spec.partition("=")
        rows = [json.loads(line) for line in open(path)]
        step = [r["step"] for r in rows]
        ax = axes[:, col]
        ax[0].set_title(label or Path(path).stem, fontsize=9)
        # The position loss alone where the run logged it (its "loss" includes the penalties).
        ax[0].semilogy(step, [r.get("position_loss", r["loss"]) for r in rows])
        if sign:
            plot_sign(ax, step, rows)
            continue
        if gate:
            plot_gate(ax, step, rows, ramp)
            continue
        if head:
            plot_head(ax, step, rows)
            continue
        if softmax:
            ax[1].plot(step, [r.get("entropy", 0) for r in rows])
            ax[1].set_ylim(-0.02, 1.02)
            ax[2].plot(step, [r.get("f_err", 0) for r in rows])
            ax[3].semilogy(step, [max(r.get("grad_17", 0), 1e-20) for r in rows])
            ax[3].set_xlabel("step")
            continue
        ax[1].plot(step, [r.get("g_sat_neg", 0) for r in rows], label="g < -0.99")
        ax[1].plot(step, [r.get("g_sat_pos", 0) for r in rows], label="g > 0.99")
        ax[1].plot(step, [r.get("g_dead", 0) for r in rows], ":", label="tanh grad = 0")
        ax[1].set_ylim(-0.05, 1.05)
        ax[2].plot(step, [r.get("pre_mean", 0) for r in rows])
        ax[2].axhspan(-3, 3, color="0.9")
        ax[3].semilogy(step, [max(r["grad_total"], 1e-20) for r in rows])
        ax[3].set_xlabel("step")
    labels = {"--sign": ["action loss", "mean of g", "corr(f, target) (batch)", "skewness of g"],
              "--softmax": ["action loss", "softmax entropy (normalised)", "|f - target| (batch)",
                            "gradient of the last 1x1 conv"],
              "--gate": ["action loss", "spread of the pre-tanh map", "score map's factor",
                         "|f - target| (batch)"],
              "--head": ["position loss", "spread of the pre-tanh map", "gradient of the first conv",
                         "gradient norm"]}.get(mode)
    if labels:
        for row, name in enumerate(labels):
            axes[row, 0].set_ylabel(name)
        if sign or gate:
            axes[1 if gate else 2, 0].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out, dpi=80)
        print(f"wrote {out}")
        return 0
    axes[0, 0].set_ylabel("position loss")
    axes[1, 0].set_ylabel("fraction of g cells")
    axes[1, 0].legend(fontsize=7)
    axes[2, 0].set_ylabel("mean pre-tanh u")
    axes[3, 0].set_ylabel("gradient norm")
    fig.tight_layout()
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
