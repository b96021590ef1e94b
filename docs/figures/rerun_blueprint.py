"""The viewer layout of the README's Rerun picture: camera with f, g and ĝ, the arm, actions and
latencies. `python rerun_blueprint.py OUT.rbl` (rerun-sdk 0.26.2) writes it for `mial_rollout`."""
import sys

import rerun.blueprint as rrb

blueprint = rrb.Blueprint(
    rrb.Horizontal(
        rrb.Vertical(
            rrb.Spatial2DView(name="camera and f", origin="/camera"),
            rrb.Horizontal(rrb.Spatial2DView(name="g", origin="/g"), rrb.Spatial2DView(name="ĝ", origin="/g_hat")),
            row_shares=[2, 1],
        ),
        rrb.Vertical(
            rrb.Spatial3DView(name="arm tip", origin="/arm"),
            rrb.TimeSeriesView(name="actions", origin="/actions", contents=["/actions/dx", "/actions/dy", "/actions/dz", "/actions/gripper"]),
            rrb.TimeSeriesView(name="latency (ms)", origin="/latency_ms"),
        ),
        column_shares=[3, 2],
    ),
    rrb.TimePanel(state="collapsed"),
    rrb.SelectionPanel(state="collapsed"),
    rrb.BlueprintPanel(state="collapsed"),
)
blueprint.save("mial_rollout", sys.argv[1])
