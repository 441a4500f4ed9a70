"""The live monitor's window: fits a 1280x800 screen with every label inside it, and its axes
carry units (from the plant the driver's params_t names)."""

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from tauctl.monitor import field_label, make_figure  # noqa: E402

STAGE = SimpleNamespace(  # the names tauctl run publishes for the LuGre stage (driver.py)
    controller="pid_tdf",
    plant_names=["X", "X_dot", "z"],
    measured_names=["meas_X", "meas_X_dot"],
    delayed_names=["alpha(t-T)"],
)
ARM = SimpleNamespace(
    controller="pr",
    plant_names=["theta1", "theta1_dot", "theta2", "theta2_dot"],
    measured_names=["meas_theta1", "meas_theta1_dot"],
    delayed_names=["x1(t-tau)", "x2(t-tau)"],
)


def test_axis_labels_carry_units_of_the_plant():
    assert field_label("setpoint", STAGE) == "setpoint [m]"
    assert field_label("u_sat", STAGE) == "u_sat [N]"
    assert field_label("measured[1]", STAGE) == "meas_X_dot [m/s]"
    assert field_label("delayed[0]", STAGE) == "alpha(t-T) [m]"
    assert field_label("u_raw", ARM) == "u_raw [N·m]"
    assert field_label("plant[3]", ARM) == "theta2_dot [rad/s]"
    assert field_label("delayed[1]", ARM) == "x2(t-tau) [rad/s]"  # PR's x2 is the rate of q1
    # before the first params_t: what telemetry.lcm promises, no field without a unit
    assert field_label("setpoint") == "setpoint [rad or m]"
    assert field_label("u_sat") == "u_sat [N·m or N]"


def test_window_fits_a_1280x800_screen_with_nothing_cut():
    for fields in (("setpoint", "measured[0]", "u_sat"), ("setpoint", "measured[0]",
                   "measured[1]", "delayed[0]", "u_raw", "u_sat")):
        fig, axes, _lines, _title = make_figure(fields)
        for ax, f in zip(axes, fields, strict=True):
            ax.set_ylabel(field_label(f, STAGE))
            ax.plot([0, 5], [-1e-3, 1e-3])
        fig.canvas.draw()
        w, h = fig.canvas.get_width_height()
        assert w <= 1280 and h <= 800 - 80, (w, h)  # room for a title bar and a panel
        r = fig.canvas.get_renderer()
        box = fig.bbox
        for ax in axes:  # everything drawn for an axis (labels, tick labels) is inside
            e = ax.get_tightbbox(r)
            assert e.x0 >= box.x0 - 0.5 and e.y0 >= box.y0 - 0.5, ax.get_ylabel()
            assert e.x1 <= box.x1 + 0.5 and e.y1 <= box.y1 + 0.5, ax.get_ylabel()
        assert axes[-1].xaxis.label.get_window_extent(r).y0 >= box.y0
        plt.close(fig)
