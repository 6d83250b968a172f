"""``servolab reproduce``: every figure of the paper as PNG plus ``summary.json``.

``summary.json`` stands alone: the versions of servolab and its main dependencies, every
field of each preset used, each run's overrides of its preset, engine, the compile time
(the first short call of each engine: numba compile or cache load) apart from each run's
time, and each figure's caption (also in ``index.md``, next to the PNGs).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

from servolab import scenarios  # noqa: E402
from servolab.reproduction import plots, provenance
from servolab.simulation import simulate  # noqa: E402

#: (figure, scenario, laws drawn, law of panel (a), panel (a) shows the error)
SECTION_V = (
    ("fig1", "sim-a", ("proposed", "finite-time", "gradient"), "proposed", False),
    ("fig2", "sim-b", ("proposed", "sigma"), "proposed", True),
)


#: Why there is no fig3 (written at the top of ``index.md``).
NO_FIG3 = (
    "The paper's Fig. 3 is the diagram of its turntable test rig (section VI): a drawing of "
    "hardware, nothing a simulation computes, so there is no fig3 here. Fig. 4-6 are "
    "sampled-data simulations of that rig (docs/reproduction.md, 'Section VI')."
)


def _say(progress: bool, text: str) -> None:
    if progress:
        print(text, flush=True)


def output_dir(out: str | Path) -> Path:
    """Create ``out`` and check that files can be written in it (before any run).

    Raises
    ------
    NotADirectoryError
        If ``out`` (or a parent) is a file.
    OSError
        If it cannot be created or written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"output directory {str(out)!r} is a file")
    out.mkdir(parents=True, exist_ok=True)
    probe = out / ".servolab-write-test"
    probe.write_text("")
    probe.unlink()
    return out


def reproduce(
    out: str | Path = "figures",
    engine: str = "fast",
    progress: bool = True,
    experiments: bool = True,
    command: str | None = None,
) -> dict[str, Any]:
    """Run the paper's simulations (and sampled-data experiments), write PNGs and a summary.

    Parameters
    ----------
    out : path
        Output directory (created; checked to be writable before any run).
    engine : {"fast", "blocks"}
        Engine of the section V runs.
    progress : bool
        Print one line per run.
    experiments : bool
        Also reproduce section VI (Fig. 4-6) with the sampled-data simulation.
    command : str, optional
        The command line to record (``servolab reproduce`` passes its own); default
        this call.

    Returns
    -------
    dict
        What ``summary.json`` holds: ``run`` (command, UTC timestamp, servolab's version
        and the hash of its sources, the git commit in a checkout:
        :func:`servolab.reproduction.provenance.run_info`),
        ``versions``, ``units``, ``null_means`` (JSON has no infinity: null), ``engine``,
        ``compile_seconds`` (per engine: the first short calls of each configuration it
        compiled or loaded), ``scenarios`` (every field of each preset used), ``runs``
        (one entry per run: :meth:`~servolab.data.result.Result.summary` plus ``figure``,
        ``overrides``, ``run_seconds`` and ``role``; fig2's noise-free run of panel (a)
        included), ``figures`` and ``captions``, and ``experiments`` (section VI).
    """
    out = output_dir(out)
    if command is None:
        command = (
            f"servolab.reproduction.reproduce.reproduce({str(out)!r}, engine={engine!r}, "
            f"experiments={experiments!r})"
        )
    summary: dict[str, Any] = {
        "run": provenance.run_info(command),
        "versions": provenance.versions(),
        "units": provenance.UNITS,
        "null_means": provenance.NULL_MEANS,
        "engine": engine,
        "compile_seconds": {},
        "scenarios": {},
        "runs": [],
        "figures": [],
        "captions": {},
    }
    for figure, name, laws, tracked_law, error in SECTION_V:
        _say(progress, f"{figure}: {name}, laws {', '.join(laws)} ({engine} engine)")
        preset = scenarios.get(name)
        summary["scenarios"][name] = provenance.scenario_fields(preset)
        results = []
        for law in laws:
            sc = scenarios.get(name, law=law)
            warm = provenance.warm_up(
                provenance.compiled_kind(engine, sc),
                lambda s=sc: simulate(provenance.short(s), engine=engine),
            )
            if warm:  # the fast engine compiles per configuration: the sum of them
                total = summary["compile_seconds"].get(engine, 0.0) + warm
                summary["compile_seconds"][engine] = round(total, 2)
            t0 = time.perf_counter()
            res = simulate(sc, engine=engine)
            seconds = time.perf_counter() - t0
            results.append(res)
            row = res.summary() | {
                "figure": figure,
                "overrides": provenance.overrides(sc)["fields"],
                "run_seconds": round(seconds, 3),
                "role": f"{figure}, law {law}",
            }
            summary["runs"].append(row)
            _say(
                progress,
                f"{figure}: {name} {law:12s} theta_hat(end)={row['theta_hat_final']} "
                f"e1_rms_after_1s={row['e1_rms_after_1s']:.2e} ({seconds:.1f} s)",
            )
        tracked = results[laws.index(tracked_law)]
        noise_free = None
        if error and tracked.scenario.noise_amplitude > 0:  # the jump's effect alone
            quiet = tracked.scenario.replace(noise_amplitude=0.0)
            t0 = time.perf_counter()
            noise_free = simulate(quiet, engine=engine)
            summary["runs"].append(noise_free.summary() | {
                "figure": figure,
                "overrides": provenance.overrides(quiet)["fields"],
                "run_seconds": round(time.perf_counter() - t0, 3),
                "role": f"{figure}(a), law {tracked_law} without the measurement noise",
            })  # fmt: skip
        captions = plots.section_v_captions(figure, results, tracked, noise_free)
        panels = plots.figure_panels(
            results, figure.replace("fig", "Fig. "), tracked, error, captions, noise_free
        )
        for panel, fig in panels.items():
            path = out / f"{figure}{panel}.png"
            plots.save(fig, path)
            summary["figures"].append(path.name)
            summary["captions"][path.stem] = captions[panel]
        _say(progress, f"{figure}: wrote {figure}*.png")
    if experiments:
        from servolab.reproduction import experiments as exp  # section VI, sampled-data

        # the sampled-data engine announces each configuration it compiles
        _say(progress, "fig4-6: section VI, sampled-data experiments exp-1..3")
        summary["experiments"] = exp.reproduce_experiments(out, progress=progress)
        captions = summary["experiments"].pop("captions")
        for name in sorted(p.name for p in out.glob("fig[456]*.png")):
            summary["figures"].append(name)
            summary["captions"][name[:-4]] = captions[name[:-4]]
    summary = provenance.finite_json(summary)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    (out / "index.md").write_text(
        "# servolab reproduce\n\n"
        + f"{NO_FIG3}\n\n"
        + "".join(f"![{n}]({n})\n\n{summary['captions'][n[:-4]]}\n\n" for n in summary["figures"])
    )
    _say(progress, f"wrote {len(summary['figures'])} figures, index.md and summary.json to {out}/")
    return summary
