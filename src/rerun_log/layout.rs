//! The layout a recording opens with (a Rerun blueprint, embedded in the `.rrd`): the room in
//! 3D with the three poses and trajectories beside the camera's view with its features,
//! the plots below the camera, the event log below the 3D view; the time panel on `sim_time`,
//! paused, the side panels folded.

use rerun::blueprint::components::{PanelState, PlayState};
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Grid, Horizontal, SelectionPanel, Spatial2DView,
    Spatial3DView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use super::sdk as rerun;
use super::{EVENTS, PLOTS, SIM_TIME, WORLD};

/// The default layout for a recording whose camera is the entity `camera`.
pub fn default_layout(camera: &str) -> Blueprint {
    let plot = |name: &str, folder: &str| -> ContainerLike {
        TimeSeriesView::new(name)
            .with_origin(format!("{PLOTS}/{folder}"))
            .into()
    };
    let left = Vertical::new([
        Spatial3DView::new("room")
            .with_origin(WORLD)
            // Ceilings and walls would hide the room from the viewer's vantage point outside
            // it; they stay in the recording, a click in the blueprint panel shows them.
            .with_contents([
                format!("+ {WORLD}/**"),
                format!("- {WORLD}/scene/ceiling/**"),
                format!("- {WORLD}/scene/walls/**"),
            ])
            .into(),
        TextLogView::new("events").with_origin(EVENTS).into(),
    ])
    .with_row_shares([3.0, 1.0]);
    let plots = Grid::new([
        plot("drift and VO error, m", "metres"),
        plot("NEES", "nees"),
        plot("VO quality and features", "vo"),
        plot("ms per frame", "ms"),
    ])
    .with_grid_columns(2);
    let right = Vertical::new([
        Spatial2DView::new("camera").with_origin(camera).into(),
        plots.into(),
    ]);
    Blueprint::new(Horizontal::new([left.into(), right.into()]).with_column_shares([1.2, 1.0]))
        // The side panels start folded away: the views get the room, a click unfolds them.
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
        // Paused: the recording opens on its end, where the verdict is, ready to scrub back.
        .with_time_panel(
            TimePanel::new()
                .with_timeline(SIM_TIME)
                .with_play_state(PlayState::Paused),
        )
}
