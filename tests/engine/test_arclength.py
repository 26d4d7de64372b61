"""The one pseudo-arclength loop (geardyn.engine.arclength) on a branch known exactly:
the unit circle x^2 + lam^2 = 1, traced from (1, 0) through its fold at lam = 1."""
import numpy as np
import pytest

from geardyn.engine import arclength


class Circle:
    """A minimal problem of arclength.trace: R(z) = x^2 + lam^2 - 1, z = (x, lam), Newton
    on [R; t . (z - z_p)], the tangent the null vector of [2x, 2 lam]. ``trap``: from a
    point with x > 0 and lam in trap[0:2] that was reached by a step longer than trap[2],
    every step fails (a point landed slightly off, which no short step continues)."""

    def __init__(self, lam_end=None, trap=None):
        self.points = [dict(z=np.array([1.0, 0.0]), t=np.array([0.0, 1.0]), ds=0.0, it=0)]
        self.branch = self.points
        self.lam_end, self.trap, self.dropped = lam_end, trap, []

    def __len__(self):
        return len(self.points)

    def last_lam(self):
        return self.points[-1]["z"][1]

    def iterations(self, point):
        return point["it"]

    def step(self, ds, max_angle):
        last = self.points[-1]
        if (self.trap and last["z"][0] > 0 and self.trap[0] <= last["z"][1] <= self.trap[1]
                and last["ds"] > self.trap[2]):
            return None, "trapped"
        z, t = last["z"], last["t"]
        zp = z + ds * t
        y = zp.copy()
        for it in range(1, 20):
            F = np.array([y @ y - 1.0, t @ (y - zp)])
            if np.max(np.abs(F)) < 1e-13:
                break
            y = y - np.linalg.solve(np.array([2 * y, t]), F)
        else:
            return None, "no convergence"
        tn = np.array([-y[1], y[0]])
        tn, _ = arclength.oriented_away(tn, 1.0, y - z)
        if arclength.turn(tn, t) > max_angle:
            return None, "turn"
        return dict(z=y, t=tn, ds=ds, it=it), ""

    def rescue(self):
        return None

    def accept(self, point, ds, last, rescued):
        self.points.append(point)

    def drop(self, keep):
        self.dropped.append(len(self.points) - keep)
        del self.points[keep:]

    def stop(self, ds):
        lam = self.points[-1]["z"][1]
        if self.lam_end is not None and self.points[-1]["z"][0] < 0 and lam <= self.lam_end:
            return True, f"reached lam={self.lam_end} past the fold"
        return None

    def stop_message(self, kind, last="", rewinds=(), ds_max=None):
        return f"{kind}: {last} ({len(rewinds)} rewinds, ds_max {ds_max})"


def test_the_loop_follows_the_circle_through_its_fold_with_its_step_control():
    opt = arclength.StepOptions(ds=0.01, ds_max=0.2, max_angle=0.5)
    pr = Circle(lam_end=0.0)
    out = arclength.trace(pr, opt)
    assert out.completed and out.rewinds == []
    Z = np.array([q["z"] for q in pr.points])
    np.testing.assert_allclose(np.hypot(Z[:, 0], Z[:, 1]), 1.0, atol=1e-12)
    assert Z[:, 1].max() > 0.999                 # through the fold at lam = 1
    ds = [q["ds"] for q in pr.points[1:]]
    assert ds[0] == 0.01 and 0.03 < max(ds) <= 0.2   # grown from the first step
    # each accepted step is the last one times clip(sqrt(target_iter / iterations), 1/2, 2)
    for a, b in zip(pr.points[1:-1], pr.points[2:]):
        f = np.clip(np.sqrt(opt.target_iter / a["it"]), 0.5, 2.0)
        assert b["ds"] == pytest.approx(min(a["ds"] * f, opt.ds_max), rel=1e-12)


def test_a_step_failing_at_ds_min_rewinds_with_shorter_steps_and_the_level_relaxes():
    opt = arclength.StepOptions(ds=0.05, ds_max=0.08, ds_min=1e-4, max_angle=0.5,
                                target_iter=8, rewind_points=30)
    pr = Circle(lam_end=0.0, trap=(0.5, 0.7, 0.03))
    out = arclength.trace(pr, opt)
    assert out.completed, out.stop_reason
    assert len(out.rewinds) == 1 and out.rewinds[0][2] == 1 and pr.dropped == [4]
    assert 0.5 <= out.rewinds[0][1] <= 0.7
    trapped = [q for q in pr.points if 0.5 <= q["z"][1] <= 0.7 and q["z"][0] > 0]
    assert len(trapped) < 30                                       # crossed within a level
    assert trapped and all(q["ds"] <= 0.08 / 4 for q in trapped)   # ds_max x 4^-1 there
    assert max(q["ds"] for q in pr.points[-5:]) > 0.02            # the level relaxed again
    # without rewinds the same trap stops the trace, and says where
    pr0 = Circle(lam_end=0.0, trap=(0.5, 0.7, 0.03))
    out0 = arclength.trace(pr0, opt.replace(max_rewinds=0))
    assert not out0.completed and out0.stop_reason.startswith("stuck: trapped (0 rewinds")


def test_the_points_cap_stops_with_the_problems_reason():
    pr = Circle()
    out = arclength.trace(pr, arclength.StepOptions(ds=0.01, max_points=7))
    assert len(pr) == 7 and not out.completed and out.stop_reason.startswith("max_points")


def test_step_options_are_validated_by_name():
    for bad, message in ((dict(ds_min=0.0), "^ds_min: must be a positive"),
                         (dict(ds=1.0), r"^ds: the first step must lie in"),
                         (dict(max_rewinds=-1), r"^max_rewinds: must be an integer >= 0"),
                         (dict(target_iter=1.5), r"^target_iter: must be an integer >= 1")):
        with pytest.raises(ValueError, match=message):
            arclength.StepOptions(**bad)
    with pytest.raises(ValueError, match=r"^dsmax: unknown tracer option"):
        arclength.StepOptions.from_options(dict(dsmax=0.1))
