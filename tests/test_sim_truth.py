"""The sim's θ truth uses the executor's and teach's definition: direction from the horn axis to the
hole centre in the tool (sensor) frame."""

import numpy as np
import pytest

from earphone_plugins.sim.truth import theta_error, true_theta_deg

DOWN = [0.0, 0.0, 0.0, np.pi, 0.0, 0.0]  # tool z down: rotation pi about base x (tool y = -base y)


def T_at(x_mm, y_mm):
    T = np.eye(4)
    T[:3, 3] = [x_mm, y_mm, -5.0]
    return T


@pytest.mark.parametrize("hole,expected", [((1.0, 0.0), 0.0), ((0.0, 1.0), 270.0), ((-1.0, 0.0), 180.0),
                                           ((0.0, -1.0), 90.0), ((1.0, -1.0), 45.0)])
def test_true_theta_in_tool_frame(hole, expected):
    got = true_theta_deg(DOWN, T_at(*hole))
    assert abs((got - expected + 180.0) % 360.0 - 180.0) < 1e-9


def test_theta_error_wraps_and_needs_an_acted_on_theta():
    class World:
        def truth(self):
            return {"T_base_housing_mm": {"left": T_at(1.0, 0.0)}}

    asm = {"phase_II": {"tcp_pose_base": DOWN, "theta_deg": 355.0}}
    got = theta_error(World(), "left", asm)
    assert got["theta_error_deg"] == pytest.approx(5.0)
    assert theta_error(World(), "left", {"phase_II": {}}) == {}


def test_each_assembly_of_a_brace_gets_its_truth_even_after_the_brace_left():
    from sim_helpers import make_cell

    from earphone_plugins.sim.truth import brace_theta_truth

    world, _, _ = make_cell(seed=1, scene={"perturb_xy_mm": 0.5,
                                           "brace_faults": [{"brace": 1, "missing_housing": "right"}]})
    H = world.housings_mm(0)
    records = []
    for side, off in (("left", 3.0), ("right", -5.0)):
        pose = [*(H[side][:3, 3] / 1000.0 + [0.0004, 0.0002, 0.001]), np.pi, 0.0, 0.0]
        records.append({"side": side, "phase_II": {"tcp_pose_base": pose,
                                                   "theta_deg": true_theta_deg(pose, H[side]) + off}})
    world.begin_exchange()  # the result handshake may come first: the brace has left the stop
    assert world.truth()["T_base_housing_mm"] == {}
    last, worst = brace_theta_truth(world, 0, records, records[-1], "left")
    assert records[0]["theta_error_deg"] == pytest.approx(3.0) and records[1]["theta_error_deg"] == pytest.approx(5.0)
    assert worst == pytest.approx(5.0) and last["theta_error_deg"] == pytest.approx(5.0)
    world.arrive(1, 0.0)  # brace 1 has no right housing: a record on that side gets no truth
    rec = {"side": "right", "phase_II": dict(records[1]["phase_II"])}
    _, worst = brace_theta_truth(world, 1, [rec], rec, "left")
    assert "theta_error_deg" not in rec and worst is None
