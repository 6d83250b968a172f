"""Every figure ``servolab reproduce`` makes: no legend over data, units, captions, summary.

One full reproduction (section V and VI) runs once for the module; each figure is checked
as it is saved (``plots.save`` is wrapped), while it is still a matplotlib figure.
"""

from __future__ import annotations

import dataclasses
import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import servolab as sl  # noqa: E402
from servolab.reproduction import plots  # noqa: E402
from servolab.reproduction.reproduce import reproduce  # noqa: E402

TRUE_LABELS = ("true value", "nominal value", "reference $x_d$")


def _display_points(line) -> np.ndarray:
    """The line's vertices in display coordinates, long segments filled every 2 px."""
    pts = line.get_transform().transform(np.asarray(line.get_xydata(), dtype=float))
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 2:
        return pts
    seg = np.hypot(*np.diff(pts, axis=0).T)
    extra = [np.linspace(pts[i], pts[i + 1], int(seg[i] // 2) + 2) for i in np.flatnonzero(seg > 2)]
    return np.vstack([pts, *extra]) if extra else pts


def legend_overlaps(fig) -> list[str]:
    """Lines with a visible point inside a legend's box (display coordinates)."""
    fig.canvas.draw()
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    boxes = [lg.get_window_extent() for lg in legends]
    found = []
    for ax in fig.axes:
        if not ax.get_visible() or not ax.axison:
            continue
        clip = ax.bbox
        for line in ax.get_lines():
            p = _display_points(line)
            if not len(p):
                continue
            inside = (p[:, 0] >= clip.x0) & (p[:, 0] <= clip.x1)
            inside &= (p[:, 1] >= clip.y0) & (p[:, 1] <= clip.y1)
            p = p[inside]
            for box in boxes:
                hit = (p[:, 0] >= box.x0) & (p[:, 0] <= box.x1)
                hit &= (p[:, 1] >= box.y0) & (p[:, 1] <= box.y1)
                if hit.any():
                    found.append(f"{ax.get_ylabel()!r}: {line.get_label()!r} ({hit.sum()} points)")
    return found


def _has_unit(text: str) -> bool:
    return "[" in text and text.rstrip().endswith("]") or "[rad]" in text


def style_problems(fig) -> list[str]:
    """Axes without units, true values drawn below an estimate, a missing caption."""
    problems = []
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.axison]
    for ax in axes:
        if not _has_unit(ax.get_ylabel()):
            problems.append(f"y label without unit: {ax.get_ylabel()!r}")
        below = [
            o
            for o in axes
            if abs(o.bbox.x0 - ax.bbox.x0) < 2 and o.bbox.y1 < ax.bbox.y0 and o is not ax
        ]
        if not _has_unit(ax.get_xlabel()) and not any(_has_unit(o.get_xlabel()) for o in below):
            problems.append(f"x axis without a labelled unit under {ax.get_ylabel()!r}")
        lines = ax.get_lines()
        true = [ln for ln in lines if ln.get_label() in TRUE_LABELS]
        others = [ln for ln in lines if ln not in true]
        for t in true:
            for o in others:
                if o.get_zorder() >= t.get_zorder():
                    problems.append(f"{t.get_label()!r} not above {o.get_label()!r}")
    label = fig._supxlabel.get_text() if fig._supxlabel is not None else ""
    if not label.strip():
        problems.append("no caption")
    return problems


def test_the_checker_finds_a_legend_over_data():
    fig, ax = plt.subplots(layout="constrained")
    t = np.linspace(0, 1, 200)
    ax.plot(t, np.ones_like(t), label="flat")
    ax.plot(t, t, label="ramp")
    ax.legend(loc="upper left")  # over the flat line at the top
    ax.set_ylim(0, 1.05)
    assert legend_overlaps(fig)
    ax.get_legend().remove()
    fig.legend(loc="outside upper center")
    assert not legend_overlaps(fig)
    ax.axvline(0.5, label="a vertical line")  # two vertices, crossing a legend in between
    ax.legend(loc="center", bbox_to_anchor=(0.5, 0.5))
    assert any("vertical" in s for s in legend_overlaps(fig))
    plt.close(fig)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("figures")
    checked = {}
    save = plots.save

    def checking_save(fig, path):
        checked[path.stem] = (legend_overlaps(fig), style_problems(fig), fig._supxlabel.get_text())
        save(fig, path)

    plots.save = checking_save
    try:
        summary = reproduce(out, progress=False)
    finally:
        plots.save = save
    return out, summary, checked


def test_reproduce_makes_every_figure_with_its_caption(reproduced):
    out, summary, checked = reproduced
    names = {f"fig{i}{c}" for i in (1, 2, 4) for c in "abc"} | {
        f"fig{i}{c}" for i in (5, 6) for c in "ab"
    }
    assert set(checked) == names == {p.stem for p in out.glob("*.png")}
    assert set(summary["captions"]) == names
    computed = {"fig1a", "fig1b", "fig2a", "fig2b", "fig4c"}  # the runs' numbers in them
    for name, (_, _, text) in checked.items():
        assert " ".join(text.split()) == summary["captions"][name], name
        if name not in computed:
            assert summary["captions"][name] == plots.CAPTIONS[name], name
        else:
            assert f"{name}_caption" in plots.CAPTIONS[name], name  # the fallback says so
    fig2a = summary["captions"]["fig2a"]
    assert "-fold" in fig2a and "hundredfold" not in fig2a
    index = (out / "index.md").read_text()
    for name in names:
        assert f"![{name}.png]({name}.png)" in index and summary["captions"][name] in index
    assert "Fig. 3" in index.splitlines()[2] and "test rig" in index  # why there is no fig3


def test_fig4c_caption_states_the_runs_numbers(reproduced):
    """Issue 43: fig4c's θ̂ values are the runs' (summary.json), 6 is named as Θ̂(0), and the
    nominal value's line style is its own (not the dashes of an estimate)."""
    import re

    _, summary, _ = reproduced
    text = summary["captions"]["fig4c"]
    exp = summary["experiments"]["exp-1"]
    for label, law in (("proposed (21)", "(21)"), ("sigma-mod (27)", "(27)")):
        assert f"{exp[label]['theta_hat_final'][-1]:.2f} under {law}" in text, text
    theta0 = summary["experiments"]["scenarios"]["exp-1"]["theta0"][-1]
    assert f"Θ̂(0) = {theta0:g}" in text and "nominal 10" in text
    memory = 1 / summary["experiments"]["scenarios"]["exp-1"]["l"]
    assert re.search(rf"1/l = {memory:g} s", text)
    assert "black dashed" in text and "(27) dash-dotted" in text


def test_section_v_captions_state_the_runs_numbers():
    """Issue 43: the times and values that fig1a, fig1b and fig2b state are the runs'."""
    import re

    from servolab.sweeps import settling_time

    runs = [sl.simulate(sl.scenarios.get("sim-a", law=law)) for law in ("proposed", "gradient")]
    cap = plots.section_v_captions("fig1", runs, runs[0])
    pr, gr = runs
    joined = float(re.search(r"from t = ([\d.]+) s on \|e1\| stays below 0.001 rad", cap["a"])[1])
    late = np.abs(pr.e1[pr.t >= joined])
    assert late.max() < 1e-3 and np.abs(pr.e1[pr.t >= joined - 0.01]).max() > 1e-3
    th = settling_time(pr.t, pr.theta_hat[:, 5], pr.theta_true[:, 5], 0.01)
    tl = settling_time(pr.t, pr.theta_hat[:, 1], pr.theta_true[:, 1], 0.01)
    assert (
        f"θ = 10 from t = {th * 1e3:.0f} ms" in cap["b"] and f"Tl/J = 1 from {tl:.2f} s" in cap["b"]
    )
    assert f"θ̂ = {gr.theta_hat[-1, 5]:.2f}" in cap["b"]
    runs = [sl.simulate(sl.scenarios.get("sim-b", law=law)) for law in ("proposed", "sigma")]
    text = plots.section_v_captions("fig2", runs, runs[0])["b"]
    pr, sg = runs
    after = pr.t >= 3.0
    tt = settling_time(pr.t[after], pr.theta_hat[after, 5], pr.theta_true[after, 5], 0.05) - 3
    assert "θ from 10 to 8 and Tl/J from 1 to 1.5" in text and f"{tt:.1f} s and" in text
    dev = np.abs(sg.theta_hat[sg.t >= 1.0] - np.asarray(sg.scenario.theta0)).max()
    assert f"every entry within {dev:.2f} after 1 s" in text


@pytest.mark.parametrize("name", ["fig1c", "fig2c", "fig4c", "fig5b", "fig6b"])
def test_captions_say_where_the_reproduction_differs_from_the_paper(name):
    text = plots.CAPTIONS[name]
    assert text.startswith("Differs from the paper") and "docs/" in text


def test_no_legend_over_data_in_any_figure(reproduced):
    _, _, checked = reproduced
    overlaps = {name: found for name, (found, _, _) in checked.items() if found}
    assert not overlaps


def test_units_true_values_on_top_and_captions_in_every_figure(reproduced):
    _, _, checked = reproduced
    problems = {name: p for name, (_, p, _) in checked.items() if p}
    assert not problems


def test_summary_json_stands_alone(reproduced):
    out, summary, _ = reproduced
    text = (out / "summary.json").read_text()
    assert '"inf"' not in text and "Infinity" not in text and "NaN" not in text
    data = json.loads(text)
    assert data == json.loads(json.dumps(summary))
    assert data["units"]["e1_rms_after_1s"] == "rad" and "infinite" in data["null_means"]
    assert data["run"]["command"].startswith("servolab.reproduction.reproduce.reproduce(")
    assert data["run"]["timestamp"].endswith("+00:00")
    assert len(data["run"]["source_sha256"]) == 64 and data["run"]["version"] == sl.__version__
    assert data["versions"]["servolab"] == sl.__version__ and "numba" in data["versions"]
    fields = {f.name for f in dataclasses.fields(sl.Scenario)}
    assert set(data["scenarios"]) == {"sim-a", "sim-b"}
    assert all(set(v) == fields for v in data["scenarios"].values())
    assert set(data["compile_seconds"]) <= {"fast"}
    runs = data["runs"]
    assert [(r["figure"], r["scenario"], r["law"]) for r in runs] == [
        ("fig1", "sim-a", "proposed"),
        ("fig1", "sim-a", "finite-time"),
        ("fig1", "sim-a", "gradient"),
        ("fig2", "sim-b", "proposed"),
        ("fig2", "sim-b", "sigma"),
        ("fig2", "sim-b", "proposed"),  # the noise-free run that fig2a draws
    ]
    assert runs[-1]["overrides"] == {"noise_amplitude": 0.0} and "noise" in runs[-1]["role"]
    assert abs(runs[0]["theta_hat_final"][-1] - 10.0) < 0.01
    assert [r["overrides"] for r in runs][:3] == [{}, {"law": "finite-time"}, {"law": "gradient"}]
    for r in runs:
        assert r["run_seconds"] > 0 and "e1_rms_after_1s" in r and "e1_rms" not in r
    exp = data["experiments"]
    assert set(exp["scenarios"]) == {"exp-1", "exp-2", "exp-3"}
    for name in ("exp-1", "exp-2", "exp-3"):
        pid, prop = exp[name]["PID"], exp[name]["proposed (21)"]
        assert "theta_hat_final" not in pid and "lambda_min_P1_final" not in pid
        assert len(prop["theta_hat_final"]) == 5
        assert prop["rms_e1_last_3s"] < pid["rms_e1_last_3s"] <= pid["max_abs_e1"]
        # the start-up spike sets max |u|; after 1 s the laws differ
        assert prop["max_abs_u_after_1s"] < prop["max_abs_u"]
        assert exp[name]["overrides"]["PID"] == {"controller": "pid"}


def test_readme_names_every_value_that_jumps_in_sim_b():
    """Issue 43: the README called sim-b's jump "an inertia increase"; KE, Tl, Tc and B jump
    too. Its sentence names each field of the preset's jump, and J's values."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    text = " ".join(readme[readme.index("After the jump of section V-B") :].split())
    text = text[: text.index(")")]
    sc = sl.scenarios.get("sim-b")
    jumped = dict(sc.jump)
    count = {"five": 5, "four": 4, "six": 6}[re.search(r"as (\w+) plant values", text)[1]]
    assert count == len(jumped)
    named = set(re.findall(r"\b(J|KE|KT|Ra|Tl|Td|Tc|B|Ts)\b", text))
    assert named == set(jumped), (named, jumped)
    assert f"J from {sc.J:g} to {jumped['J']:g} kg m²" in text
