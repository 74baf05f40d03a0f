"""The layouts saved in recordings as their default blueprint (declared apart from the logging).

Episode: the town from above (whole map, ego, traffic, route, lights) and a view that follows the
ego heading up; the ego BEV with the predicted waypoints; its visibility map with the same
waypoints; time series of the controls, the speed against the controller's target, and the
command. Drive (a collected dataset): the same world and ego views, and per watched slot its
estimated BEV with observed and refurbished waypoints and its visibility map.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from lbw.record import streams as s
from lbw.sim.town import Town

FOLLOW = s.FOLLOW
FOLLOW_AHEAD = 40.0  # [m] shown ahead of the ego in the follow view
FOLLOW_BEHIND = 15.0  # [m]
FOLLOW_SIDE = 30.0  # [m] to each side


def town_view(town: Town) -> rrb.Spatial2DView:
    """The whole town, north up (the y flip at ``world`` makes world y point up on screen)."""
    x0, y0, x1, y1 = town.bounds
    return rrb.Spatial2DView(
        name="Town",
        origin="/",
        contents=["+ /world/**", f"- /{FOLLOW}"],
        visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0]),
    )


def follow_view() -> rrb.Spatial2DView:
    """Around the ego, heading up: the view's space is :data:`FOLLOW`."""
    return rrb.Spatial2DView(
        name="Around the ego",
        origin=f"/{FOLLOW}",
        contents=["+ /world/**"],
        visual_bounds=rrb.VisualBounds2D(
            x_range=[-FOLLOW_SIDE, FOLLOW_SIDE], y_range=[-FOLLOW_AHEAD, FOLLOW_BEHIND]
        ),
    )


def bev_view(name: str, space: str, bev: str, extra: list[str]) -> rrb.Spatial2DView:
    return rrb.Spatial2DView(
        name=name, origin=f"/{space}", contents=[f"+ /{bev}/**"] + [f"+ /{e}/**" for e in extra]
    )


def series_views() -> rrb.Vertical:
    return rrb.Vertical(
        rrb.TimeSeriesView(name="Controls", origin=f"/{s.CONTROLS}"),
        rrb.TimeSeriesView(name="Speed [m/s]", origin=f"/{s.SPEED}"),
        rrb.TimeSeriesView(name="Command", origin=f"/{s.COMMAND}"),
    )


def panels() -> tuple:
    """Side panels folded away, the time panel kept (it scrubs through the frames)."""
    return (
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=s.SIM_TIME, play_state="paused"),
    )


def episode_blueprint(town: Town) -> rrb.Blueprint:
    ego = rrb.Vertical(
        bev_view("Ego BEV + waypoints", s.EGO, s.BEV, []),
        bev_view("Ego visibility", s.EGO, s.VISIBILITY_MAP, [s.BEV_WAYPOINTS]),
    )
    world = rrb.Vertical(follow_view(), town_view(town), row_shares=[3, 2])
    return rrb.Blueprint(
        rrb.Horizontal(world, ego, series_views(), column_shares=[5, 3, 3]),
        *panels(),
    )


def drive_blueprint(town: Town, slots: int) -> rrb.Blueprint:
    watched = [
        rrb.Vertical(
            bev_view(f"Watched {k}: estimated BEV + waypoints", s.watched(k), s.watched_bev(k), []),
            bev_view(
                f"Watched {k}: visibility", s.watched(k), s.watched_visibility(k), [s.watched_waypoints(k)]
            ),
        )
        for k in range(slots)
    ]
    ego = rrb.Vertical(
        bev_view("Ego BEV + waypoints", s.EGO, s.BEV, []),
        bev_view("Ego visibility", s.EGO, s.VISIBILITY_MAP, [s.BEV_WAYPOINTS]),
    )
    world = rrb.Vertical(follow_view(), town_view(town), row_shares=[3, 2])
    series = rrb.Vertical(
        rrb.TimeSeriesView(name="Speed [m/s]", origin=f"/{s.SPEED}"),
        rrb.TimeSeriesView(name="Command", origin=f"/{s.COMMAND}"),
    )
    return rrb.Blueprint(
        rrb.Horizontal(world, ego, *watched, series, column_shares=[5, 3] + [3] * slots + [2]),
        *panels(),
    )
