"""Every figure ksyn draws, in one place; matplotlib is the optional extra `[plot]`.

Figures are built with matplotlib's object API (`matplotlib.figure.Figure` and `savefig`), so no
pyplot state, no GUI backend and no `matplotlib.use()` call: a library function never changes the
caller's matplotlib setup. A command offering `--plot` calls `require()` before its work starts, so
a machine without matplotlib hears which extra to install at once, not after minutes of computing.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ksyn_runtime.errors import UserInputError

#: What to tell a user without matplotlib.
INSTALL_HINT = "pip install 'ksyn[plot]' (in a checkout: .venv/bin/pip install -e '.[plot]')"


def require(flag: str = "--plot") -> None:
    """Raise a one-line `UserInputError` naming the extra when matplotlib is not installed."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UserInputError(f"{flag} needs matplotlib, which is not installed: {INSTALL_HINT}") from None


def _figure(figsize: tuple[float, float]) -> Any:
    require()
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _save(fig: Any, path: str) -> None:
    try:
        fig.savefig(path, dpi=120)
    except OSError as exc:
        raise UserInputError(f"cannot write the plot: {exc.strerror or exc}", str(path)) from None


def synergy_comparison(result: dict, path: str) -> None:
    """Fig. 7-like figure of a synergy comparison: NSE (a) and PA (b) against the number of components."""
    comps = result["components"]
    fig = _figure((9, 4.2))
    axes = fig.subplots(1, 2)
    styles = {"kernelized": "o-", "manipulation": "s--", "complex": "^-.", "kernelized_eq7": "o:"}
    labels = {"kernelized": "kernelized synergies", "manipulation": "manipulation synergies [16]",
              "complex": "complex synergies [17]", "kernelized_eq7": "kernelized, Eq. 7 end point only"}
    for method, out in result["methods"].items():
        style, label = styles.get(method, "o-"), labels.get(method, method)
        axes[0].plot(comps, 100 * np.asarray(out["nse"]), style, label=label)
        axes[1].plot(comps, 100 * np.asarray(out["pa"]), style, label=label)
    axes[0].set_ylabel("normalized square error (%)")
    axes[1].set_ylabel("primitive accuracy (%)")
    for ax, tag in zip(axes, "ab", strict=True):
        ax.set_xlabel("number of synergistic components")
        ax.set_xticks(comps)
        ax.grid(alpha=0.3)
        ax.set_title(f"({tag})", loc="left")
    ceiling = result.get("ceiling") or {}
    if "pa" in ceiling:
        axes[0].axhline(100 * ceiling["nse"], color="grey", lw=0.8, ls=":", label="demonstrator noise")
        axes[1].axhline(100 * ceiling["pa"], color="grey", lw=0.8, ls=":", label="demonstrator noise")
    axes[1].set_ylim(0, 100)
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, fontsize=8, loc="lower center", ncol=3, frameon=False)
    fig.suptitle("Precision grasp + rotation on the 6 test objects (simulated demonstrations)", fontsize=9)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    _save(fig, path)


def confusion_matrix(result: dict[str, Any], path: str, title: str = "") -> None:
    """The normalised confusion matrix of a perception evaluation as a PNG (the paper's Fig. 9)."""
    M = np.asarray(result["confusion"])
    cols = result["columns"]
    rows = [r if result["per_class_accuracy"].get(r) is not None else f"{r} (not segmented)" for r in result["rows"]]
    if not any(M[:, -1]):       # no "unknown" answers: drop the empty column
        M, cols = M[:, :-1], cols[:-1]
    fig = _figure((0.42 * len(cols) + 3, 0.42 * len(rows) + 2.5))
    ax = fig.subplots()
    im = ax.imshow(M, cmap="Blues", vmin=0.0, vmax=1.0)
    ax.set_xticks(range(len(cols)), cols, rotation=90)
    ax.set_yticks(range(len(rows)), rows)
    ax.set_xlabel("predicted label")
    ax.set_ylabel("true label")
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if M[i, j] > 0:
                ax.text(j, i, f"{M[i, j]:.1f}".lstrip("0") if M[i, j] < 1 else "1",
                        ha="center", va="center", fontsize=6, color="white" if M[i, j] > 0.5 else "black")
    ax.set_title(title or f"Normalised confusion matrix, accuracy {result['accuracy']:.1%} (n = {result['n']})")
    fig.colorbar(im, ax=ax, fraction=0.03)
    fig.tight_layout()
    _save(fig, path)
