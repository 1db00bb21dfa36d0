//! A person who mistypes a scene must be told where and what: every kind of bad input below
//! must produce an error that names the line and the key (and, where it helps, what is valid).

use std::path::Path;

use scenes::{SceneError, load_str};

/// A small valid scene; each test breaks one thing in it.
const BASE: &str = r#"name = "t"
duration = 30.0
[materials.wall]
kind = "brick"
brick_color = [0.5, 0.3, 0.2]
mortar_color = [0.8, 0.8, 0.8]
brick_size = [0.24, 0.075]
mortar = 0.01
[materials.plain]
kind = "plain"
color = [0.9, 0.9, 0.9]
[world]
ceiling_height = 3.0
[[world.rooms]]
name = "office"
center = [0.0, 0.0]
size = [6.0, 5.0]
walls = "wall"
floor = "plain"
ceiling = "plain"
[[world.boxes]]
name = "desk"
position = [2.0, 1.0, 0.0]
size = [1.0, 0.6, 0.75]
material = "wall"
[[world.lights]]
kind = "point"
name = "lamp"
position = [0.0, 0.0, 2.8]
intensity = 1.0
range = 8.0
[camera]
fov_deg = 90.0
rate = 30.0
[[mission]]
action = "takeoff"
altitude = 1.0
[[mission]]
action = "hold"
duration = 20.0
"#;

/// The 1-based line of the first line of `text` that contains `needle`.
fn line_of(text: &str, needle: &str) -> usize {
    text.lines()
        .position(|l| l.contains(needle))
        .unwrap_or_else(|| panic!("`{needle}` not in scene"))
        + 1
}

fn errors(text: &str) -> Vec<SceneError> {
    match load_str(text, Path::new("bad.toml")) {
        Ok(_) => panic!("scene loaded but should not:\n{text}"),
        Err(e) => e.0,
    }
}

/// Replace `from` by `to` in the base scene, load it, and check the first error's key, line and
/// message.
fn expect(from: &str, to: &str, key: &str, message_part: &str) {
    assert!(BASE.contains(from), "`{from}` not in base scene");
    let text = BASE.replacen(from, to, 1);
    let errs = errors(&text);
    let e = errs
        .iter()
        .find(|e| e.key == key)
        .unwrap_or_else(|| panic!("no error at key `{key}`; got:\n{errs:#?}"));
    // The line of the changed text that holds the key's last segment.
    let leaf = key.rsplit('.').next().unwrap().split('[').next().unwrap();
    let changed = to
        .lines()
        .find(|l| l.trim_start().starts_with(leaf))
        .unwrap_or_else(|| to.lines().next().unwrap());
    let want_line = line_of(&text, changed.trim());
    assert_eq!(e.line, want_line, "wrong line for `{key}`: {e}");
    assert!(
        e.message.contains(message_part),
        "message for `{key}` lacks `{message_part}`: {e}"
    );
    let shown = e.to_string();
    assert!(
        shown.starts_with(&format!("bad.toml:{want_line}:")) && shown.contains(key),
        "display names file, line and key: {shown}"
    );
}

#[test]
fn the_base_scene_is_valid() {
    load_str(BASE, Path::new("ok.toml")).expect("base scene loads");
}

#[test]
fn unknown_top_level_key() {
    expect(
        "duration = 30.0",
        "duration = 30.0\nspeed = 2.0",
        "speed",
        "unknown field `speed`",
    );
}

#[test]
fn misspelt_key_lists_the_valid_ones() {
    expect(
        "fov_deg = 90.0",
        "fov_degs = 90.0",
        "camera.fov_degs",
        "expected one of",
    );
}

#[test]
fn misspelt_key_inside_a_tagged_table() {
    expect(
        "mortar = 0.01",
        "morter = 0.01",
        "materials.wall.morter",
        "`mortar`",
    );
}

#[test]
fn wrong_type() {
    expect(
        "rate = 30.0",
        "rate = \"fast\"",
        "camera.rate",
        "invalid type",
    );
}

#[test]
fn unknown_material_kind_lists_the_kinds() {
    expect(
        "kind = \"plain\"",
        "kind = \"marble\"",
        "materials.plain.kind",
        "checker",
    );
}

#[test]
fn negative_size() {
    expect(
        "size = [6.0, 5.0]",
        "size = [6.0, -5.0]",
        "world.rooms[0].size",
        "positive",
    );
}

#[test]
fn field_of_view_of_180_degrees_or_more() {
    expect(
        "fov_deg = 90.0",
        "fov_deg = 180.0",
        "camera.fov_deg",
        "0..180",
    );
}

#[test]
fn triangulation_parallax_out_of_range() {
    expect(
        "rate = 30.0\n[[mission]]",
        "rate = 30.0\n[vo]\ntriangulation_parallax = 45.0\n[[mission]]",
        "vo.triangulation_parallax",
        "0.05..=10",
    );
}

#[test]
fn negative_waypoint_miss() {
    expect(
        "duration = 20.0\n",
        "duration = 20.0\n[pass]\nmax_waypoint_miss = -0.3\n",
        "pass.max_waypoint_miss",
        "positive",
    );
}

#[test]
fn bundle_window_too_small() {
    expect(
        "rate = 30.0\n[[mission]]",
        "rate = 30.0\n[vo]\nlocal_ba_keyframes = 2\n[[mission]]",
        "vo.local_ba_keyframes",
        "3..=20",
    );
}

#[test]
fn zero_camera_rate() {
    expect("rate = 30.0", "rate = 0.0", "camera.rate", "positive");
}

#[test]
fn light_inside_no_room() {
    expect(
        "position = [0.0, 0.0, 2.8]",
        "position = [9.0, 0.0, 2.8]",
        "world.lights[0].position",
        "inside no room",
    );
}

#[test]
fn light_above_the_ceiling() {
    expect(
        "position = [0.0, 0.0, 2.8]",
        "position = [0.0, 0.0, 3.5]",
        "world.lights[0].position",
        "inside no room",
    );
}

#[test]
fn mission_point_inside_a_box() {
    expect(
        "action = \"hold\"\nduration = 20.0",
        "action = \"goto\"\nposition = [2.0, 1.0, 0.5]",
        "mission[1].position",
        "desk",
    );
}

#[test]
fn mission_point_inside_a_wall() {
    expect(
        "action = \"hold\"\nduration = 20.0",
        "action = \"goto\"\nposition = [3.02, 0.0, 1.0]",
        "mission[1].position",
        "inside no room",
    );
}

#[test]
fn fault_after_the_end() {
    let text = format!("{BASE}[[faults]]\nkind = \"camera_freeze\"\nat = 45.0\n");
    let errs = errors(&text);
    let e = &errs[0];
    assert_eq!(e.key, "faults[0].at");
    assert_eq!(e.line, line_of(&text, "at = 45.0"));
    assert!(e.message.contains("outside the run"), "{e}");
}

#[test]
fn fault_that_runs_past_the_end() {
    let text = format!("{BASE}[[faults]]\nkind = \"camera_freeze\"\nat = 25.0\nduration = 10.0\n");
    let e = &errors(&text)[0];
    assert_eq!(e.key, "faults[0].duration");
    assert_eq!(e.line, line_of(&text, "duration = 10.0"));
}

#[test]
fn unknown_fault_kind_lists_the_kinds() {
    let text = format!("{BASE}[[faults]]\nkind = \"camera_freez\"\nat = 5.0\n");
    let e = &errors(&text)[0];
    assert_eq!(e.key, "faults[0].kind");
    assert_eq!(e.line, line_of(&text, "camera_freez"));
    assert!(e.message.contains("camera_freeze"), "{e}");
}

#[test]
fn parameter_of_another_fault_kind() {
    let text = format!("{BASE}[[faults]]\nkind = \"camera_freeze\"\nat = 5.0\nfactor = 2.0\n");
    let e = &errors(&text)[0];
    assert_eq!(e.key, "faults[0].factor");
    assert_eq!(e.line, line_of(&text, "factor = 2.0"));
}

#[test]
fn undefined_material_lists_the_defined_ones() {
    expect(
        "walls = \"wall\"",
        "walls = \"walls\"",
        "world.rooms[0].walls",
        "defined materials: plain, wall",
    );
}

#[test]
fn colour_channel_out_of_range() {
    expect(
        "color = [0.9, 0.9, 0.9]",
        "color = [0.9, 1.5, 0.9]",
        "materials.plain.color",
        "0..=1",
    );
}

#[test]
fn unknown_vehicle_preset_lists_the_presets() {
    let text = BASE.replacen("[camera]", "[vehicle]\npreset = \"x999\"\n[camera]", 1);
    let e = &errors(&text)[0];
    assert_eq!(e.key, "vehicle.preset");
    assert_eq!(e.line, line_of(&text, "x999"));
    assert!(e.message.contains("x250"), "{e}");
}

#[test]
fn a_vehicle_too_heavy_to_hover() {
    let text = BASE.replacen("[camera]", "[vehicle]\nmass = 5.0\n[camera]", 1);
    let e = &errors(&text)[0];
    assert_eq!(e.key, "vehicle.max_thrust");
    assert!(e.message.contains("weight"), "{e}");
}

#[test]
fn unknown_camera_mount_says_what_is_valid() {
    expect(
        "fov_deg = 90.0",
        "mount = \"up\"",
        "camera.mount",
        "\"forward\", \"down\"",
    );
}

#[test]
fn exposure_longer_than_the_frame_period() {
    expect(
        "rate = 30.0",
        "rate = 30.0\nexposure = 0.05",
        "camera.exposure",
        "frame period",
    );
}

#[test]
fn takeoff_into_the_ceiling() {
    expect(
        "altitude = 1.0",
        "altitude = 2.9",
        "mission[0].altitude",
        "ceiling",
    );
}

#[test]
fn fault_naming_a_light_that_does_not_exist() {
    let text = format!(
        "{BASE}[[faults]]\nkind = \"lights_off\"\nat = 5.0\nlights = [\"lamp\", \"lamp2\"]\n"
    );
    let e = &errors(&text)[0];
    assert_eq!(e.key, "faults[0].lights[1]");
    assert_eq!(e.line, line_of(&text, "lamp2"));
    assert!(e.message.contains("named lights: [lamp]"), "{e}");
}

#[test]
fn probability_above_one() {
    let text = format!("{BASE}[[faults]]\nkind = \"link_loss\"\nat = 5.0\nprobability = 1.5\n");
    let e = &errors(&text)[0];
    assert_eq!(e.key, "faults[0].probability");
    assert_eq!(e.line, line_of(&text, "probability = 1.5"));
}

#[test]
fn missing_required_key() {
    let text = BASE.replacen("duration = 30.0\n", "", 1);
    let e = &errors(&text)[0];
    assert!(e.message.contains("missing field `duration`"), "{e}");
    assert!(e.line >= 1);
}

#[test]
fn syntax_error_has_its_line_and_column() {
    let text = BASE.replacen("rate = 30.0", "rate = 30.0 fps", 1);
    let e = &errors(&text)[0];
    assert_eq!(e.line, line_of(&text, "30.0 fps"));
    assert!(e.column > 1, "{e}");
}

#[test]
fn several_problems_are_all_reported() {
    let text = BASE
        .replacen("fov_deg = 90.0", "fov_deg = 200.0", 1)
        .replacen("range = 8.0", "range = -1.0", 1);
    let errs = errors(&text);
    let keys: Vec<&str> = errs.iter().map(|e| e.key.as_str()).collect();
    assert!(keys.contains(&"camera.fov_deg"), "{keys:?}");
    assert!(keys.contains(&"world.lights[0].range"), "{keys:?}");
}

#[test]
fn a_missing_file_is_a_clear_error() {
    let e = scenes::load_file(Path::new("/nonexistent/scene.toml")).unwrap_err();
    assert!(e.to_string().contains("cannot read scene file"), "{e}");
}

#[test]
fn a_tiled_image_without_a_size_says_how_to_give_one() {
    let text = BASE.replacen(
        "kind = \"plain\"\ncolor = [0.9, 0.9, 0.9]",
        "kind = \"image\"\npath = \"poster_bar_chart.png\"",
        1,
    );
    let errs = errors(&text);
    let e = errs
        .iter()
        .find(|e| e.key == "materials.plain.size")
        .unwrap_or_else(|| panic!("no error at the size; got:\n{errs:#?}"));
    assert!(e.message.contains("size = [width, height]"), "{e}");
    assert!(e.message.contains("fit = \"face\""), "{e}");
    assert_eq!(e.line, line_of(&text, "[materials.plain]"), "{e}");
}

#[test]
fn a_face_fitted_image_with_a_size_is_told_it_has_none() {
    expect(
        "kind = \"plain\"\ncolor = [0.9, 0.9, 0.9]",
        "kind = \"image\"\npath = \"poster_bar_chart.png\"\nfit = \"face\"\nsize = [1.0, 0.5]",
        "materials.plain.size",
        "no meaning with `fit = \"face\"`",
    );
}

#[test]
fn an_unknown_image_fit_lists_the_fits() {
    expect(
        "kind = \"plain\"\ncolor = [0.9, 0.9, 0.9]",
        "kind = \"image\"\npath = \"poster_bar_chart.png\"\nfit = \"stretch\"",
        "materials.plain.fit",
        "`stretch`, expected `tile` or `face`",
    );
}
