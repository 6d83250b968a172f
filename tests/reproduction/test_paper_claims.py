"""The quantitative claims of section V (Fig. 1 and Fig. 2), each able to fail."""

from __future__ import annotations

import contextlib
import difflib
import io
import re
from pathlib import Path

import numpy as np
import pytest

import servolab as sl
from servolab.reproduction import report

THETA, TL = 5, 1  # columns of theta = K1/J and Tl/J


def _rel(value, true):
    return abs(value - true) / abs(true)


@pytest.mark.parametrize("law", ["proposed", "finite-time"])
def test_fig1_proposed_laws_converge_by_two_seconds(cached_run, law):
    res = cached_run("sim-a", law=law)
    i2 = res.at(2.0)
    assert _rel(res.theta_hat[i2, THETA], 10.0) < 0.005
    assert _rel(res.theta_hat[i2, TL], 1.0) < 0.005
    # and they stay there
    assert np.all(np.abs(res.theta_hat[i2:, THETA] - 10.0) < 0.05)
    assert np.max(np.abs(res.e1[res.t >= 0.5])) < 1e-3


def _settle(res, column, true, band=0.01):
    """First time after which the estimate stays within ``band`` (relative) of ``true``."""
    bad = np.flatnonzero(np.abs(res.theta_hat[:, column] - true) > band * abs(true))
    return res.t[bad[-1] + 1] if bad.size else res.t[0]


def test_fig1_finite_time_law_is_faster_than_proposed(cached_run):
    """Section V-A: "the FT adaptive law (31) ... achieves the best convergence speed".

    It depends on the regularisation delta of ||H1|| in (31), below which the law is
    linear. With the default delta = 0.05 (converged at h = 2e-4 s) (31) reaches the 5 %
    band of Tl/J first; with delta = 0.02 (needs h = 1e-4 s) it also reaches the 1 % band
    first and ||H1|| (= ||P1 Theta_tilde|| up to Delta, Lemma 1) is less than half of
    (21)'s at 0.5 s and 1 s. theta_hat itself settles within 0.1 s under both laws.
    """
    pr = cached_run("sim-a", law="proposed")
    ft = cached_run("sim-a", law="finite-time")
    assert _settle(ft, TL, 1.0, band=0.05) < _settle(pr, TL, 1.0, band=0.05)
    sharp = cached_run("sim-a", law="finite-time", ft_delta=0.02, rk4_step=1e-4)
    assert _settle(sharp, TL, 1.0) < _settle(pr, TL, 1.0)
    for t in (0.5, 1.0):
        assert np.linalg.norm(sharp.H1[sharp.at(t)]) < 0.5 * np.linalg.norm(pr.H1[pr.at(t)])
    assert max(_settle(ft, THETA, 10.0), _settle(pr, THETA, 10.0)) < 0.05  # README: 50 ms


def test_fig1_gradient_is_inaccurate(cached_run):
    """README: "the gradient law (25) ends about 60 % off in theta"."""
    res = cached_run("sim-a", law="gradient")
    assert 0.55 < _rel(res.theta_hat[-1, THETA], 10.0) < 0.65


def test_fig2_proposed_tracks_the_jump(cached_run):
    res = cached_run("sim-b", law="proposed")
    i8 = res.at(8.0)
    assert _rel(res.theta_hat[i8, THETA], 8.0) < 0.02
    assert _rel(res.theta_hat[i8, TL], 1.5) < 0.03
    # before the jump it had learnt the old values
    assert _rel(res.theta_hat[res.at(2.9), THETA], 10.0) < 0.02


def test_fig2_sigma_modification_is_bounded_but_does_not_converge(cached_run):
    res = cached_run("sim-b", law="sigma")
    assert np.all(np.isfinite(res.theta_hat)) and np.max(np.abs(res.theta_hat)) < 20
    after = res.t >= 8.0
    assert np.min(np.abs(res.theta_hat[after, THETA] - 8.0)) > 0.2 * 8.0
    assert np.min(np.abs(res.theta_hat[after, TL] - 1.5)) > 0.2 * 1.5


def test_sigma_modification_as_printed_diverges_without_projection():
    """(27) pulls theta_hat to zero; (10) divides by it. The error says when and where."""
    sc = sl.scenarios.get("sim-a", law="sigma", sigma_target="zero", projection=False)
    with pytest.raises(sl.SimulationDiverged) as info:
        sl.simulate(sc)
    err = info.value
    assert 0.0 < err.time < 2.0
    assert err.signal in sl.model.state_names(2, 6) and abs(err.value) > sc.divergence_bound
    assert f"t = {err.time:.6g} s" in str(err) and err.signal in str(err)


def test_sigma_modification_as_printed_with_projection_sits_on_the_bound(cached_run):
    res = cached_run("sim-a", law="sigma", sigma_target="zero")
    sc = res.scenario
    # a step that crosses the bound is split there: theta_hat never undershoots it
    assert np.min(res.theta_hat[:, THETA]) >= sc.theta_min
    assert np.median(res.theta_hat[res.t > 5, THETA]) < 2 * sc.theta_min


def test_only_the_sum_of_the_two_x2_weights_is_learnt(cached_run):
    """Psi holds -x2 twice: P1 is singular (Lemma 2 says not PE) and Gamma sets the split."""
    res = cached_run("sim-a", law="proposed")
    lam_max = np.array([np.linalg.eigvalsh(P)[-1] for P in res.P1[res.t > 0.5]])
    assert np.all(np.abs(res.pe_margin[res.t > 0.5]) < 1e-9 * lam_max)
    equal = cached_run("sim-a", law="proposed", gamma=(10, 5, 5, 5, 10, 5))
    for r, ratio in ((res, 25 / 10), (equal, 1.0)):
        th = r.theta_hat[-1]
        assert abs(th[0] / th[4] - ratio) < 1e-6  # the split is Gamma's, not the data's
    # ... while the sum is close to K2/J + B/J = 2.8 whichever the split (not exactly: the
    # near-collinear friction column tanh(100 x2) - tanh(x2) takes a share of the -x2 signal)
    for r in (res, equal):
        assert _rel(r.theta_hat[-1, [0, 4]].sum(), 2.8) < 0.05


def test_reproduction_page_is_what_the_code_gives(cached_run):
    """docs/reproduction.md is written by servolab.reproduction.report; the committed page
    must match."""
    committed = (Path(__file__).resolve().parents[2] / "docs" / "reproduction.md").read_text()
    computed = report.page(report.compute(run=cached_run))
    if committed != computed:
        diff = "".join(
            difflib.unified_diff(
                committed.splitlines(True), computed.splitlines(True), "committed", "computed"
            )
        )
        pytest.fail(
            "docs/reproduction.md differs from what the code gives; run "
            f"`python -m servolab.reproduction.report --write docs/reproduction.md`:\n{diff}"
        )


def test_readme_the_section_v_regressor_is_not_pe(cached_run):
    """README: lambda_min(P1) is zero up to round-off (< 1e-15) after 0.5 s; alpha1/J and
    alpha2/J do not converge to (0, 0.7)."""
    for law in ("proposed", "finite-time", "gradient"):
        res = cached_run("sim-a", law=law)
        assert np.abs(res.pe_margin[res.t > 0.5]).max() < 1e-15, law
        a1, a2 = res.theta_hat[-1, 2], res.theta_hat[-1, 3]
        assert abs(a1) > 0.05 or abs(a2 - 0.7) > 0.05, law


def test_readme_projection_is_inactive_in_the_proposed_and_finite_time_runs(cached_run):
    for name in ("sim-a", "sim-b"):
        for law in ("proposed", "finite-time"):
            res = cached_run(name, law=law)
            assert res.theta_hat[:, THETA].min() > res.scenario.theta_min, (name, law)


def test_readme_error_control_redoes_at_most_66_steps_in_the_papers_runs(cached_run):
    """README: "In the paper's runs the error control redoes at most 66 of 75 000 steps"."""
    for name, law in (
        ("sim-a", "proposed"),
        ("sim-a", "finite-time"),
        ("sim-a", "gradient"),
        ("sim-b", "proposed"),
        ("sim-b", "sigma"),
    ):
        res = cached_run(name, law=law)
        n_steps = round(res.scenario.t_final / res.scenario.rk4_step)
        assert n_steps == 75_000 and res.extra["steps_redone"] <= 66, (name, law)


def test_readme_fast_engine_within_1_8e_5_of_blocks_at_15_s(cached_run):
    """README: at t = 15 s the fast engine is within 1.8e-5 of the blocks engine (proposed
    law, sim-a; every law: benchmarks/engines.py --agreement sim-a). About 20 s."""
    fast = cached_run("sim-a", law="proposed")
    blocks = cached_run("sim-a", engine="blocks", law="proposed")
    assert blocks.t[-1] == 15.0
    assert np.abs(fast.theta_hat[-1] - blocks.theta_hat[-1]).max() < 1.8e-5


def test_fig2a_the_jump_shows_without_noise_and_hides_under_it(cached_run):
    """Caption of Fig. 2(a): the jump raises the noise-free error more than a hundredfold,
    and that rise stays below the noise's own level."""
    from servolab.reproduction.plots import moving_rms

    clean = cached_run("sim-b", law="proposed", noise_amplitude=0.0)
    noisy = cached_run("sim-b", law="proposed")
    rc = moving_rms(clean)
    before, after = (clean.t > 2.0) & (clean.t < 2.9), (clean.t > 3.0) & (clean.t < 5.0)
    assert rc[after].max() > 100 * rc[before].max()
    assert np.sqrt(np.mean(clean.e1[after] ** 2)) < np.sqrt(np.mean(noisy.e1[after] ** 2))


def test_fig5b_band_on_u_comes_from_the_speed_estimate():
    """Caption of Fig. 5(b)/6(b): with the true speed instead of Levant's differentiator of
    the quantised encoder, u is smooth (its band a tenth or less)."""
    from servolab.reproduction import experiments as ex

    sc = sl.scenarios.get("exp-2", law="proposed", controller="adaptive")
    default, exact = ex.simulate_sampled(sc), ex.simulate_sampled(sc, velocity="exact")
    assert report.band(exact) < 0.1 * report.band(default)


def _readme_block(after: str, lang: str) -> str:
    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    rest = text[text.index(after) :]
    start = rest.index(f"```{lang}\n") + len(lang) + 4
    return rest[start : rest.index("```", start)]


def test_readme_example_runs_and_prints_what_it_says():
    code = _readme_block("## A short example", "python")
    said = _readme_block("## A short example", "text").splitlines()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, "README.md", "exec"), {})
    printed = out.getvalue().splitlines()
    assert len(printed) == len(said) == 3
    assert printed[0] == said[0] and printed[2] == said[2]
    # the second line is the round-off of a zero eigenvalue: its digits vary by machine
    pattern = r"lambda_min\(P1\) at 15 s: (-?\de[-+]\d\d), zero to round-off: True"
    for line in (printed[1], said[1]):
        match = re.fullmatch(pattern, line)
        assert match and abs(float(match.group(1))) < 1e-15, line


def test_figure_captions_say_what_the_runs_show(cached_run):
    """The "Observe" parts of plots.CAPTIONS, at the strength they are worded."""
    from servolab.reproduction import experiments as ex
    from servolab.sweeps import settling_time

    for law in ("proposed", "finite-time"):  # fig1b: theta within 50 ms, Tl/J within 1 s
        r = cached_run("sim-a", law=law)
        assert _settle(r, THETA, 10.0) < 0.05 and _settle(r, TL, 1.0) < 1.0, law
    r = cached_run("sim-b", law="proposed")  # fig2b: the jump followed within about 2 s
    after = r.t >= 3.0
    for j in (THETA, TL):
        t = settling_time(r.t[after], r.theta_hat[after, j], r.theta_true[after, j], 0.05)
        assert t - 3.0 < 2.5, j
    sig = cached_run("sim-b", law="sigma")  # fig2b: sigma-modification stays near Theta_hat(0)
    dev = np.abs(sig.theta_hat[sig.t >= 1.0] - np.asarray(sig.scenario.theta0)).max()
    assert dev < 0.2
    runs = ex.run_experiment("exp-1")  # fig4c: no estimate converges; theta_hat ends near 6
    for label in ("sigma-mod (27)", "proposed (21)"):
        res = runs[label]
        off = np.abs(res.theta_hat[-1] - res.theta_true[-1]) / np.abs(res.theta_true[-1])
        assert off.min() > 0.05 and 5.5 < res.theta_hat[-1, -1] < 6.5, label


def test_fig2a_caption_states_what_the_noise_free_run_shows(cached_run):
    """Issue 22: the caption's numbers are the runs' (it said "a hundredfold for a second or
    two"; the error rises from about 1e-6 to 6e-4 rad and takes seconds to come back)."""
    from servolab.reproduction import plots

    quiet, noisy = cached_run("sim-b", noise_amplitude=0.0), cached_run("sim-b")
    text = plots.fig2a_caption(quiet, noisy)
    e, t = np.abs(quiet.e1), quiet.t
    before, peak = e[(t >= 2.0) & (t < 3.0)].max(), e[t >= 3.0].max()
    found = [float(x) for x in re.findall(r"\d\.\de-\d+", text)]
    assert found[0] == pytest.approx(before, rel=0.05) and found[1] == pytest.approx(peak, rel=0.05)
    assert 100 < peak / before < 1000 and f"about {peak / before:.0f}-fold" in text
    back = float(re.search(r"from t = (\d+\.\d) s", text).group(1))
    assert np.all(e[t >= back + 0.1] < 10 * before)
    assert np.any(e[(t > 3.5) & (t < back)] > 10 * before)
    assert "within the noise's own level" in text
    assert peak < np.abs(noisy.e1[noisy.t >= 1.0]).max()
