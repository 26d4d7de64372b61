"""Every frequency response of the paper's figures traces 0.80 -> 1.05 with the defaults.

Figs. 3 and 5-10 and the drag Cases I-IV at zeta = 0.013 and 0.02, the paper's N_max = 6,
eta = 2 (harmonics up to 6 w), default tracer options (Hill off: it does not steer the
tracer; the figures' own runs have it on). Where a step fails even at ds_min the tracer
rewinds and retraces with smaller steps by itself (geardyn.engine.continuation); the
test asserts that every branch completes and that it found its way without the caller
choosing step settings. The bifurcation diagrams of Figs. 11-15 are traced by
``reproduce.py`` (tests/test_reproduce.py asserts their completeness).
"""
import pytest

import geardyn

CONFIGS = (
    [(f"Case {c}, zeta {z}", dict(case=c, zeta=z)) for c in ("I", "II", "III", "IV")
     for z in (0.013, 0.02)]
    + [("Fig. 7, zeta 0.015", dict(zeta=0.015))]
    + [(f"Fig. 8, k_C4 {k}", dict(k_C4=k)) for k in (1562.3, 1279.2)]
    + [(f"Fig. 9, I_f {v}", dict(I_f=v)) for v in (0.1376, 0.1433, 0.1434)]
    + [(f"Fig. 10, I_ou {v}", dict(I_ou=v)) for v in (4.97e-4, 4.61e-4)]
)


@pytest.mark.parametrize("name,kw", CONFIGS, ids=[c[0] for c in CONFIGS])
def test_response_completes_with_defaults(name, kw):
    kw = dict(kw)
    p = geardyn.paper_parameters(case=kw.pop("case", "IV"), zeta=kw.pop("zeta", 0.013), **kw)
    df = geardyn.hbm_response(p, 0.80, 1.05, nmax=6, eta=2, stability=False)
    assert df.completed, (name, df.stop_reason)
    br = df.branch
    assert br.lam[0] == 0.80 and abs(br.lam[-1] - 1.05) < 1e-12


@pytest.mark.parametrize("nmax,eta", [(1, 1), (3, 1), (6, 1), (6, 2), (12, 2)])
def test_fig05_harmonic_sets_complete(nmax, eta):
    p = geardyn.paper_parameters(zeta=0.013)
    df = geardyn.hbm_response(p, 0.80, 1.05, nmax=nmax, eta=eta, stability=False)
    assert df.completed, df.stop_reason


def test_rewind_rescues_a_branch_that_stops_at_ds_min():
    """Case III, zeta = 0.02 with 512 samples per period: at w_bar 0.8789 a grazing fold
    turns the branch within 1e-5 of arclength; with the rewinds off the trace stops there,
    with them (default) it completes, and the rewinds are listed."""
    p = geardyn.paper_parameters(case="III", zeta=0.02)
    with pytest.warns(UserWarning, match=r"^hbm_response: .* step size below ds_min"):
        stuck = geardyn.hbm_response(p, 0.80, 1.05, nmax=6, eta=2, nt=512, stability=False,
                                     max_rewinds=0)
    assert not stuck.completed and "ds_min" in stuck.stop_reason
    lam_stuck = stuck.branch.lam[-1]
    done = geardyn.hbm_response(p, 0.80, 1.05, nmax=6, eta=2, nt=512, stability=False)
    br = done.branch
    assert done.completed, done.stop_reason
    assert br.rewinds and all(abs(lam - lam_stuck) < 1e-3 for _, lam, _ in br.rewinds)


def test_forcing_homotopy_finds_a_start_newton_does_not():
    """Case III, zeta = 0.013 at w_bar = 1.05: Newton from the linear response fails (the
    gear rattles there); the forcing homotopy reaches the solution and the trace down to
    0.80 completes."""
    p = geardyn.paper_parameters(case="III", zeta=0.013)
    df = geardyn.hbm_response(p, 1.05, 0.80, nmax=6, eta=2, stability=False)
    br = df.branch
    assert br.start == "forcing homotopy"
    assert df.completed, df.stop_reason
