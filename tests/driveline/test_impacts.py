"""Impact and energy measures (geardyn.driveline.measures.impacts, geardyn.driveline.impacts,
geardyn.engine.energy): closed-form checks on a free mass in a clearance and on sinusoids,
the regime/impact-count agreement on the paper's response, the energy balance of HBM and
NS, and HBM against NS at the driveline's periodic points.

Closed form (the free mass in a clearance): a mass m moving freely between two flanks
at +-b/2 with linear contact springs k_c (the dead-zone law KIND_GEAR with sigma = inf),
undamped and unforced. In free flight the speed is constant; in contact the motion is
half a period of the contact oscillator (omega_c = sqrt(k_c/m)), leaving the flank at the
entry speed. Started at the centre with speed v0 the motion is periodic with period
T = 2 b/v0 + 2 pi/omega_c, one impact per flank per period at speed v0 (kinetic energy
1/2 m v0^2 each), the first drive-flank entry at t = b/(2 v0). This is the linear
(Hookean) contact model of impact mechanics, e.g. W. J. Stronge, Impact Mechanics,
Cambridge University Press, 2000 (contact duration pi/omega_c, no energy lost without
contact damping); the piecewise-linear solution is written out in :func:`exact_orbit`.
"""
import numpy as np
import pytest

import geardyn
from geardyn.driveline import impacts as im
from geardyn.driveline.maps import frequency_task
from geardyn.driveline.measures import REGIME_TOL, impacts
from geardyn.engine import forces, hbm
from geardyn.engine.energy import element_mass, energy_balance
from geardyn.engine.newton import solve_fixed
from geardyn.engine.starts import linear_guess
from geardyn.engine.system import make_system

M, KC, B, V0 = 0.5, 2.0e4, 0.01, 0.4
WC = np.sqrt(KC / M)
T = 2 * B / V0 + 2 * np.pi / WC
W = 2 * np.pi / T
FREE = make_system([[M]], [[0.0]], [[0.0]],
                   [(np.ones(1), forces.KIND_GEAR, forces.gear_pars(k_g=KC, b=B, sigma_g=np.inf))],
                   x_scale=[B], outputs={"d4": np.ones(1)}, omega_ref=1.0)


def exact_orbit(t):
    """(x, x', x'') of the free mass in the clearance (module docstring), started at the
    centre moving towards the drive flank."""
    t = np.mod(np.asarray(t, float), T)
    t1, tc, tf = B / (2 * V0), np.pi / WC, B / V0
    x, v, a = np.empty_like(t), np.empty_like(t), np.zeros_like(t)
    phases = [(0.0, t1), (t1, t1 + tc), (t1 + tc, t1 + tc + tf), (t1 + tc + tf, t1 + 2 * tc + tf),
              (t1 + 2 * tc + tf, T + 1.0)]
    for k, (lo, hi) in enumerate(phases):
        s = (t >= lo) & (t < hi)
        u = t[s] - lo
        if k == 0:
            x[s], v[s] = V0 * u, V0
        elif k == 1:
            x[s], v[s], a[s] = (B / 2 + V0 / WC * np.sin(WC * u), V0 * np.cos(WC * u),
                                -V0 * WC * np.sin(WC * u))
        elif k == 2:
            x[s], v[s] = B / 2 - V0 * u, -V0
        elif k == 3:
            x[s], v[s], a[s] = (-B / 2 - V0 / WC * np.sin(WC * u), -V0 * np.cos(WC * u),
                                V0 * WC * np.sin(WC * u))
        else:
            x[s], v[s] = -B / 2 + V0 * u, V0
    return x, v, a


def test_free_mass_in_a_clearance_by_time_integration():
    """NS path (dense output of the integrator, accelerations from the equations): one
    impact per flank per period at +-v0, at the closed-form times, energy m v0^2 per period;
    no work done and none dissipated."""
    sim = geardyn.simulate(FREE, W, 3, x0=[0.0, V0], samples_per_period=1024, tol=1e-11,
                           lyapunov=False)
    y = np.column_stack([sim.q.T, sim.qdot.T])
    row = im.ns_measures(FREE, W, y, 3, B)
    assert row["impacts_drive"] == 1.0 and row["impacts_coast"] == 1.0
    assert row["impact_energy"] == pytest.approx(M * V0 ** 2, rel=1e-7)
    assert row["rattle_power"] == pytest.approx(M * V0 ** 2 / T, rel=1e-7)
    assert row["impact_speed_max"] == pytest.approx(V0, rel=1e-7)
    imp = impacts(y[:, 0], y[:, 1], B, M, T, 3, periodic=False)
    t_drive = B / (2 * V0) + np.arange(3) * T
    t_coast = t_drive + np.pi / WC + B / V0
    assert np.allclose(imp.times, np.sort(np.concatenate([t_drive, t_coast])), rtol=0, atol=1e-9)
    # (without x'': the cubic's derivative alone, second order: 2e-6 at omega_c h = 0.02)
    assert np.allclose(imp.velocities, np.tile([V0, -V0], 3), rtol=1e-5, atol=0)
    assert list(imp.flanks) == [1, -1] * 3
    # the mass an element's coordinate feels is m here
    assert element_mass(FREE, 0) == M
    # no forcing: no input; the elastic contacts dissipate nothing (to the quadrature)
    assert row["energy_input"] == 0.0 and np.isnan(row["energy_residual"])
    assert abs(row["dissipated_mesh"]) < 1e-8 * M * V0 ** 2


@pytest.mark.parametrize("K,tol", [(40, 2e-5), (160, 1e-6)])
def test_free_mass_in_a_clearance_by_harmonic_synthesis(K, tol):
    """HBM path (the time reconstruction of harmonics, with their derivatives): the exact
    orbit's Fourier series truncated at K harmonics gives the impacts and entry speed to the
    truncation error of the series (x'' is continuous, so the coefficients of x decay as
    k^-4: the entry speed converges as K^-3)."""
    basis = hbm.HarmonicBasis(K, 1)
    t = T * np.arange(basis.nt) / basis.nt
    X = (basis.P @ exact_orbit(t)[0])[:, None]
    row = im.hbm_measures(FREE, basis, X, W, B, M)
    assert row["impacts_drive"] == 1.0 and row["impacts_coast"] == 1.0
    assert row["impact_speed_max"] == pytest.approx(V0, rel=tol)
    assert row["impact_energy"] == pytest.approx(M * V0 ** 2, rel=2 * tol)
    assert abs(row["dissipated_mesh"]) < 1e-12


def test_entry_velocity_is_fourth_order():
    """On exact samples: either velocity estimate alone is second order at the contact
    entry (the force switches on there: a jump in the third derivative), their average
    (used when x'' is known) fourth order. omega_c h = 0.25 is the driveline's value at
    2048 samples per period (omega_c = 2 pi 4.44 kHz, T at w_bar = 0.9); the numbers are
    those quoted in geardyn.driveline.measures.impacts."""
    def worst(N, with_acc):
        err = 0.0
        for off in np.linspace(0.01, 0.99, 23):
            t = T * (np.arange(N) + off) / N
            x, v, a = exact_orbit(t)
            r = impacts(x, v, B, M, T, 1, rhoddot=a if with_acc else None)
            assert r.drive == 1.0 and r.coast == 1.0
            err = max(err, abs(r.velocities[0] / V0 - 1), abs(-r.velocities[1] / V0 - 1))
        return err
    n_coarse = int(round(WC * T / 0.25))           # omega_c h = 0.25
    one, avg = worst(n_coarse, False), worst(n_coarse, True)
    assert 1e-4 < one < 1e-3 and avg < 1e-5
    one4, avg4 = worst(4 * n_coarse, False), worst(4 * n_coarse, True)
    assert one / one4 == pytest.approx(16, rel=0.2)        # O(h^2)
    assert avg / avg4 > 150                                # O(h^4): 256 nominal


def test_sinusoids_through_the_flanks():
    """rho = A cos(w t) through both flanks: one impact on each per period at speed
    w sqrt(A^2 - b^2/4) (closed form); a dip below b/2 of 0.5 REGIME_TOL is a graze, not an
    impact, one of 2 REGIME_TOL an impact at speed a w."""
    b, w = 1e-4, 2 * np.pi * 50.0
    t = np.arange(2048) / 2048 / 50.0
    A = 0.08e-3
    r = impacts(A * np.cos(w * t), -A * w * np.sin(w * t), b, 1.0, 1 / 50.0, 1,
                rhoddot=-A * w * w * np.cos(w * t))
    assert (r.drive, r.coast) == (1.0, 1.0)
    assert np.allclose(np.abs(r.velocities), w * np.sqrt(A ** 2 - b ** 2 / 4), rtol=1e-9)
    assert r.energy == pytest.approx(w ** 2 * (A ** 2 - b ** 2 / 4), rel=1e-9)
    for a, n in ((0.5 * REGIME_TOL, 0.0), (2 * REGIME_TOL, 1.0)):
        rho = b / 2 + a * np.cos(w * t)            # leaves the drive flank by a
        r = impacts(rho, -a * w * np.sin(w * t), b, 1.0, 1 / 50.0, 1)
        assert r.drive == n and r.coast == 0.0 and r.grazes == 1 - n
        if n:
            assert r.velocities[0] == pytest.approx(a * w, rel=1e-6)


def test_mesh_mass_from_eqs_1c_1d():
    p = geardyn.paper_parameters()
    dl = geardyn.Driveline(p)
    assert dl.mesh_mass == pytest.approx(1 / (p.R_iu ** 2 / p.I_ie + p.R_ou ** 2 / p.I_ou),
                                         rel=1e-14)
    assert dl.mesh_mass == pytest.approx(0.3462, abs=1e-4)
    # the reduced System's unloaded-mesh coordinate feels the same mass (gauge-free)
    assert element_mass(dl.system(), 1) == pytest.approx(dl.mesh_mass, rel=1e-12)
    q = geardyn.Driveline(p.replace(I_ou=0.5 * p.I_ou))
    assert q.mesh_mass < dl.mesh_mass


@pytest.fixture(scope="module")
def nominal():
    p = geardyn.paper_parameters("IV", zeta=0.013)
    return p, geardyn.hbm_response(p, 0.8, 1.05, nmax=6, eta=2)


def test_regimes_and_impact_counts_agree(nominal):
    """Every point of the paper's response: regime "none" has no impact and no impact
    energy; "single" impacts the drive flank only; "double" impacts the coast flank too,
    unless its min delta_4 stays above -b/2 (a coast graze within REGIME_TOL: classified
    double, no contact)."""
    p, df = nominal
    df = df.to_frame()
    b_mm = p.b * 1e3
    counts = df["regime"].value_counts()
    assert counts["none"] > 20 and counts["single"] > 20 and counts["double"] > 20
    none = df[df.regime == "none"]
    assert (none.impacts_drive == 0).all() and (none.impacts_coast == 0).all()
    assert (none.impact_energy == 0).all() and (none.rattle_power == 0).all()
    single = df[df.regime == "single"]
    assert (single.impacts_drive >= 1).all() and (single.impacts_coast == 0).all()
    assert (single.impact_energy > 0).all()
    double = df[df.regime == "double"]
    touched = double.d4_min <= -b_mm / 2
    assert (double.impacts_coast[touched] >= 1).all()
    assert (double.impacts_coast[~touched] == 0).all()
    assert (~touched).sum() < 0.1 * len(double)
    # the power is the energy per period times the excitation frequency
    f = df.wbar * p.omega_n / (2 * np.pi)
    assert np.allclose(df.rattle_power, df.impact_energy * f, rtol=1e-12)


def test_hbm_energy_balance_closes(nominal):
    """Input = modal damping + clutch hysteresis (+ the elastic meshes, ~0) at every HBM
    point, to the AFT quadrature (the Galerkin balance, geardyn.engine.energy)."""
    _, df = nominal
    df = df.to_frame()
    assert (df.energy_input > 0).all() and (df.dissipated_clutch > 0).all()
    assert df.energy_residual.abs().max() < 1e-5
    assert (df.dissipated_mesh.abs() < 1e-6 * df.energy_input).all()
    closed = df.dissipated_damping + df.dissipated_clutch + df.dissipated_mesh
    assert np.allclose(closed, df.energy_input, rtol=1e-5)


def test_energy_balance_catches_an_error():
    """The residual can fail: the same samples with the velocity scaled by 1 % leave a
    residual of the order of 1 %."""
    p = geardyn.paper_parameters("IV", zeta=0.013)
    S = geardyn.Driveline(p).system()
    basis = hbm.HarmonicBasis(6, 1)
    w = 0.85 * S.omega_ref
    X = solve_fixed(S, basis, linear_guess(S, basis, w), 0.85).y.reshape(basis.H, S.n)
    t, x, xd, _ = im.hbm_samples(basis, X, w)
    good = energy_balance(S, t, w, x, xd)
    bad = energy_balance(S, t, w, x, 1.01 * xd)
    assert abs(good.residual) < 1e-8 and 3e-3 < abs(bad.residual) < 3e-2


WBARS = (0.85, 0.9, 0.95, 1.0)


def test_hbm_against_ns_at_periodic_points():
    """Case IV, zeta = 0.013, at w_bar where NS (tol 1e-7) is periodic and lands on a stable
    HBM point that is an orbit (return residual <= 0.05): the same impacts (none: with
    N_max = 6 no impacting HBM point is an orbit) and the same energies within 3 x the
    HBM truncation error, estimated as the change of each energy from N_max = 6 to
    N_max = 12 at the same point, plus 2e-5 of the input for the NS's own convergence
    (its steady state is accepted at 100 tol)."""
    p = geardyn.paper_parameters("IV", zeta=0.013)
    S = geardyn.Driveline(p).system()
    ns = geardyn.simulate_sweep(p, WBARS, direction="up", progress=False, tol=1e-7)
    hb = frequency_task(p, "T_Du", 1.0, np.array(WBARS), harmonics=True)
    full6, b12 = hbm.HarmonicBasis(6, 2), hbm.HarmonicBasis(12, 1)
    keys = ("energy_input", "dissipated_damping", "dissipated_clutch")
    compared = 0
    for k, row in ns.to_frame().iterrows():
        assert row.motion == "periodic" and abs(row.energy_residual) < 1e-6
        dev = np.max(np.abs(np.stack([hb[c][k] for c in ("d4_max", "d4_mean", "d4_min")])
                            - np.array([[row.d4_max], [row.d4_mean], [row.d4_min]])), axis=0)
        j = int(np.nanargmin(dev))
        assert dev[j] < 1e-3 and hb["stable"][k, j] == 1.0 and hb["orbit"][k, j] == 1.0
        assert hb["impacts_drive"][k, j] == row.impacts_drive == 0
        assert hb["impacts_coast"][k, j] == row.impacts_coast == 0
        w = row.wbar * S.omega_ref
        X6 = hbm.to_reduced(hb["X"][k, j], full6)                 # (6, 1) layout
        res = solve_fixed(S, b12, hbm.pad(X6, b12.H, S.n), row.wbar)  # padded to 12 w
        assert res.converged
        m12 = im.hbm_measures(S, b12, res.y.reshape(b12.H, S.n), w, p.b)
        for key in keys:
            trunc = abs(hb[key][k, j] - m12[key])
            assert abs(hb[key][k, j] - row[key]) <= 3 * trunc + 2e-5 * row.energy_input, \
                (row.wbar, key, hb[key][k, j], row[key], m12[key])
        compared += 1
    assert compared == len(WBARS)
