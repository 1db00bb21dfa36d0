//! A lockstep flight whose every action is tied to sim time (no waits on acknowledgements)
//! is repeatable to the bit with the stand-in; and when the external nav stops in flight the
//! stand-in levels, lands, says why in STATUSTEXT and disarms.

use std::time::Duration;

#[allow(deprecated)]
use bridge::mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, SET_GPS_GLOBAL_ORIGIN_DATA};
use bridge::{BlockingBridge, BridgeConfig, Telemetry};
use nalgebra::{Isometry3, Translation3};
use sim::physics::{PhysicsOptions, Quad};
use sim::sensors::Sensors;
use sim::sitl_json::SitlJsonBackend;
use sim::standin::{self, StandinConfig};
use vobench::closed_loop::nav_in_mavlink_frames;

struct Run {
    nav: bridge::NavStats,
    /// Distance of the truth from the set-point (home + 1.2 m up), same grid, from 8 s on.
    hold: Vec<f64>,
    /// (t µs, true position ENU bits) on a fixed sim-time grid.
    track: Vec<(u64, [u64; 3])>,
    texts: Vec<String>,
    armed_at_end: bool,
    final_height: f64,
}

#[allow(deprecated)]
fn run(duration_s: f64, nav_until_s: Option<f64>) -> Run {
    run_with(duration_s, nav_until_s, BridgeConfig::default(), 10.0)
}

#[allow(deprecated)]
fn run_with(
    duration_s: f64,
    nav_until_s: Option<f64>,
    bcfg: BridgeConfig,
    viso_delay_ms: f32,
) -> Run {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/office_hover.toml");
    let scene = scenes::load_file(std::path::Path::new(path)).unwrap();
    let quad = Quad::for_scenario(&scene, &PhysicsOptions::default()).unwrap();
    let home = quad.start().position;
    let mut backend =
        SitlJsonBackend::bind("127.0.0.1:0", quad, Sensors::for_scenario(&scene, 1)).unwrap();
    let mut cfg = StandinConfig::instance(0);
    cfg.mavlink_addr = "127.0.0.1:0".parse().unwrap();
    cfg.physics_addr = backend.local_addr().unwrap();
    cfg.seed = 1;
    let fc = standin::spawn(cfg).unwrap();
    let b = BlockingBridge::connect(&format!("tcpout:{}", fc.mavlink_addr), bcfg).unwrap();
    let mut events = b.subscribe();
    // (sim time ms, action)
    let params = [
        ("VISO_TYPE", 1.0),
        ("EK3_SRC1_POSXY", 6.0),
        ("EK3_SRC1_VELXY", 6.0),
        ("EK3_SRC1_POSZ", 6.0),
        ("EK3_SRC1_VELZ", 6.0),
        ("EK3_SRC1_YAW", 6.0),
        ("GPS1_TYPE", 0.0),
        ("VISO_DELAY_MS", viso_delay_ms),
    ];
    let mut done = [false; 4];
    let mut next_nav = 0;
    let mut track = Vec::new();
    let mut texts = Vec::new();
    let mut armed = false;
    let mut last = home;
    let mut hold = Vec::new();
    loop {
        let st = backend
            .step_deferred(Duration::from_secs(10))
            .unwrap()
            .expect("stand-in steps")
            .state;
        let t = st.t_us;
        if t > (duration_s * 1e6) as u64 {
            break;
        }
        if !done[0] && t >= 100_000 {
            done[0] = true;
            for (k, v) in params {
                b.set_param_nowait(k, v).unwrap();
            }
            b.send(&MavMessage::SET_GPS_GLOBAL_ORIGIN(
                SET_GPS_GLOBAL_ORIGIN_DATA {
                    latitude: 515_000_000,
                    longitude: -1_250_000,
                    altitude: 20_000,
                    target_system: 1,
                    time_usec: 0,
                },
            ))
            .unwrap();
        }
        if !done[1] && t >= 2_000_000 {
            done[1] = true;
            b.command_nowait(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .unwrap();
        }
        if !done[2] && t >= 2_100_000 {
            done[2] = true;
            b.command_nowait(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            )
            .unwrap();
        }
        if !done[3] && t >= 2_200_000 {
            done[3] = true;
            b.command_nowait(
                MavCmd::MAV_CMD_NAV_TAKEOFF,
                [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 1.2],
            )
            .unwrap();
        }
        let nav_on = nav_until_s.is_none_or(|s| t < (s * 1e6) as u64);
        if nav_on && t >= next_nav {
            next_nav = t + 33_333;
            let pose = Isometry3::from_parts(Translation3::from(st.position - home), st.attitude);
            let est = nav_in_mavlink_frames(t, &pose, &st.velocity);
            b.send_nav(&est, t).unwrap();
        }
        b.advance(t).unwrap();
        backend.answer_with_link_bytes(b.bytes_sent()).unwrap();
        if t % 10_000 < 834 {
            track.push((
                t,
                [
                    st.position.x.to_bits(),
                    st.position.y.to_bits(),
                    st.position.z.to_bits(),
                ],
            ));
            if t >= 8_000_000 {
                hold.push((st.position - home - nalgebra::Vector3::new(0.0, 0.0, 1.2)).norm());
            }
        }
        last = st.position;
    }
    // Telemetry is for the report only: it never steered the run.
    std::thread::sleep(Duration::from_millis(200));
    for e in BlockingBridge::try_events(&mut events) {
        match e {
            Telemetry::StatusText { text, .. } => texts.push(text),
            Telemetry::Heartbeat { armed: a, .. } => armed = a,
            _ => {}
        }
    }
    let nav = b.nav_stats();
    b.close();
    fc.stop();
    let _ = backend.step_deferred(Duration::from_millis(200));
    let _ = backend.answer();
    Run {
        nav,
        hold,
        track,
        texts,
        armed_at_end: armed,
        final_height: last.z - home.z,
    }
}

#[test]
fn a_lockstep_standin_flight_is_repeatable_to_the_bit() {
    let (a, b) = (run(12.0, None), run(12.0, None));
    assert!(
        a.texts.iter().any(|t| t.contains("Takeoff to 1.20 m")),
        "{:?}",
        a.texts
    );
    assert!(
        a.final_height > 1.0,
        "did not take off: {:.2} m",
        a.final_height
    );
    assert_eq!(a.track.len(), b.track.len());
    let first_diff = a.track.iter().zip(&b.track).position(|(x, y)| x != y);
    assert_eq!(first_diff, None, "runs differ from sample {first_diff:?}");
}

#[test]
fn losing_external_nav_in_flight_levels_lands_and_says_so() {
    let r = run(20.0, Some(8.0));
    assert!(
        r.texts
            .iter()
            .any(|t| t.contains("EKF Failsafe: external nav lost")),
        "{:?}",
        r.texts
    );
    assert!(
        r.texts.iter().any(|t| t.contains("Landed: disarmed")),
        "{:?}",
        r.texts
    );
    assert!(!r.armed_at_end);
    assert!(
        r.final_height.abs() < 0.1,
        "not on the floor: {:.2} m",
        r.final_height
    );
}

#[test]
fn the_standin_holds_through_a_late_lossy_link() {
    // 60 ms ± 20 ms latency and 20 % loss on the whole nav stream (seeded), VISO_DELAY_MS
    // set to the mean delay as an integrator would.
    use bridge::{FaultKind, FaultWindow, LinkFaults};
    let faults = LinkFaults::new(
        7,
        0.0,
        vec![
            FaultWindow {
                start_us: 0,
                end_us: None,
                kind: FaultKind::Latency {
                    latency_s: 0.06,
                    jitter_s: 0.02,
                },
            },
            FaultWindow {
                start_us: 0,
                end_us: None,
                kind: FaultKind::Loss { probability: 0.2 },
            },
        ],
    );
    let r = run_with(
        30.0,
        None,
        BridgeConfig {
            faults,
            ..Default::default()
        },
        60.0,
    );
    let rms = (r.hold.iter().map(|e| e * e).sum::<f64>() / r.hold.len() as f64).sqrt();
    let worst = r.hold.iter().cloned().fold(0.0, f64::max);
    println!(
        "lossy late link: hold RMS {rms:.4} m, max {worst:.4} m over {} samples",
        r.hold.len()
    );
    println!("link: {:?}", r.nav);
    assert!(
        r.nav.lost > 100 && r.nav.lost < r.nav.offered / 3,
        "{:?}",
        r.nav
    );
    assert!(r.final_height > 1.0);
    assert!(rms < 0.05, "hold RMS {rms:.4} m (max {worst:.4} m)");
}
