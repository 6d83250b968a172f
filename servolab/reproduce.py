"""``servolab reproduce``: every figure of the paper as PNG plus ``summary.json``."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from servolab import plots, scenarios  # noqa: E402
from servolab.simulate import simulate  # noqa: E402

#: (figure, scenario, laws drawn, law of panel (a), panel (a) shows the error)
SECTION_V = (
    ("fig1", "sim-a", ("proposed", "finite-time", "gradient"), "proposed", False),
    ("fig2", "sim-b", ("proposed", "sigma"), "proposed", True),
)


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, flush=True)


def reproduce(
    out: str | Path = "figures",
    engine: str = "fast",
    progress: bool = True,
    experiments: bool = True,
) -> dict[str, Any]:
    """Run the paper's simulations (and sampled-data experiments), write PNGs and a summary.

    Parameters
    ----------
    out : path
        Output directory (created).
    engine : {"fast", "blocks"}
        Engine of the section V runs.
    progress : bool
        Print one line per run.
    experiments : bool
        Also reproduce section VI (Fig. 4-6) with the sampled-data simulation.

    Returns
    -------
    dict
        What ``summary.json`` holds: one entry per run with final estimates and errors.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"engine": engine, "runs": [], "figures": []}
    for figure, name, laws, tracked_law, error in SECTION_V:
        _say(progress, f"{figure}: {name}, laws {', '.join(laws)} ({engine} engine)")
        results = []
        for law in laws:
            t0 = time.perf_counter()
            res = simulate(scenarios.get(name, law=law), engine=engine)
            results.append(res)
            row = res.summary() | {"figure": figure, "seconds": time.perf_counter() - t0}
            summary["runs"].append(row)
            _say(
                progress,
                f"{figure}: {name} {law:12s} theta_hat(end)="
                f"{[round(v, 4) for v in row['theta_hat_final']]} "
                f"e1_rms={row['e1_rms']:.2e} ({row['seconds']:.1f} s)",
            )
        tracked = results[laws.index(tracked_law)]
        for panel, fig in plots.figure_panels(
            results, figure.replace("fig", "Fig. "), tracked, error
        ).items():
            path = out / f"{figure}{panel}.png"
            fig.savefig(path, dpi=120)
            plt.close(fig)
            summary["figures"].append(path.name)
        _say(progress, f"{figure}: wrote {figure}*.png")
    if experiments:
        from servolab import experiments as exp  # section VI, sampled-data
        from servolab._jit import announce_first_use
        from servolab.sampled import sampled_loop

        _say(progress, "fig4-6: section VI, sampled-data experiments exp-1..3")
        if progress:  # the sampled-data engine is compiled once, for all three
            announce_first_use("sampled", [sampled_loop])
        summary["experiments"] = exp.reproduce_experiments(out, progress=progress)
        summary["figures"] += sorted(p.name for p in out.glob("fig[456]*.png"))
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    _say(progress, f"wrote {len(summary['figures'])} figures and summary.json to {out}/")
    return summary
