"""The viewer layout that travels with a recording: the robot and events beside the time series."""

from __future__ import annotations

from typing import Any

from scara_gym.faults.obstruction import JOINT_NAMES
from scara_gym.recording.entities import (
    EVENTS,
    HEALTH,
    SIM_TIME,
    TRUE_STATE,
    WORLD,
    joint_entity,
    joint_unit,
)

EYE_POSITION_M = (0.95, -0.95, 0.95)  # the 3D view's camera, looking at the arm's reach
EYE_TARGET_M = (0.2, 0.0, 0.3)


def build_blueprint(rrb: Any) -> Any:
    """3D view and events on the left; per-joint currents and torque, estimator vs truth on the right."""
    joint_panels = []
    for joint in JOINT_NAMES:
        joint_panels.append(
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"joints/{joint}/current", name=f"{joint} current [A]"),
                rrb.TimeSeriesView(
                    origin=joint_entity(joint, "torque"), name=f"{joint} {joint_unit(joint)}"
                ),
                row_shares=[2, 1],
                name=joint,
            )
        )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin=WORLD,
                    name="Robot",
                    eye_controls=rrb.EyeControls3D(
                        position=list(EYE_POSITION_M), look_target=list(EYE_TARGET_M)
                    ),
                ),
                rrb.TextLogView(origin=EVENTS, name="Events"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.Grid(*joint_panels, grid_columns=2),
                rrb.Horizontal(
                    rrb.TimeSeriesView(
                        name="Estimator vs truth",
                        contents=["estimator/**", f"{TRUE_STATE}/**"],
                    ),
                    rrb.TimeSeriesView(origin=HEALTH, name="Health (wear)"),
                    rrb.TimeSeriesView(origin="agent", name="Agent"),
                ),
                row_shares=[3, 1],
            ),
            column_shares=[2, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=SIM_TIME, state="expanded"),
    )
