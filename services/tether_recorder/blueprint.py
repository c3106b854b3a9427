"""The default layout: the map and the event log on the left; Fiedler value, errors,
distances and phi_i on the right. Sent as the recording's default blueprint, so a viewer
opens the file (or a live stream) laid out like this; users may rearrange it.
"""

from __future__ import annotations

from typing import Any

from tether_recorder.scene import Scene


def default_blueprint(scene: Scene) -> Any:
    import rerun.blueprint as rrb

    x0, x1, y0, y1 = scene.view_bounds()
    error = "formation error Σ|q_i - q_j - c_ij|²" if scene.kind == "formation" else \
        "error (max distance to p*, heading)"
    right = [
        rrb.TimeSeriesView(origin="/metrics/fiedler", name="Fiedler value λ2"),
        rrb.TimeSeriesView(origin="/metrics", name=error,
                           contents=["/metrics/error", "/metrics/heading_error"]),
        rrb.TimeSeriesView(origin="/metrics/distance", name="minimum distances (m)"),
        rrb.TimeSeriesView(origin="/metrics/phi", name="φ_i per agent",
                           plot_legend=rrb.PlotLegend(visible=scene.n <= 8)),
        rrb.TimeSeriesView(origin="/metrics/messages", name="neighbour messages per tick"),
    ]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="/world", name=f"{scene.name}: map",
                                  # the map is y-flipped (scene.py): so are its bounds
                                  visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1],
                                                                   y_range=[-y1, -y0])),
                rrb.TextLogView(origin="/events", name="events"),
                row_shares=[5, 1],
            ),
            rrb.Vertical(*right),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
        collapse_panels=True,
    )
