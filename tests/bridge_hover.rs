//! The stand-in flies the default scene on the real MuJoCo physics (JSON SITL backend on
//! loopback) with ground truth as its external nav, driven by the bridge over MAVLink: take
//! off to the scene's 1.2 m and hold. The backend holds each answer until the bench has sent
//! that step's MAVLink, so the run is lockstep.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use bridge::{BlockingBridge, BridgeConfig, CopterMode, NavFormat};
use nalgebra::{Isometry3, Translation3};
use sim::physics::{PhysicsOptions, Quad};
use sim::sensors::Sensors;
use sim::sitl_json::SitlJsonBackend;
use sim::standin::{self, StandinConfig};
use vobench::closed_loop::nav_in_mavlink_frames;

fn office_hover() -> scenes::Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/office_hover.toml");
    scenes::load_file(std::path::Path::new(path)).unwrap()
}

/// Fly `scene`; returns (sim time µs, distance from the set-point, m) from 10 s after take-off
/// for 60 s.
fn fly(scene: &scenes::Scenario, nav_format: NavFormat) -> Vec<(u64, f64)> {
    let quad = Quad::for_scenario(scene, &PhysicsOptions::default()).unwrap();
    let home = quad.start().position;
    let sensors = Sensors::for_scenario(scene, 1);
    let mut backend = SitlJsonBackend::bind("127.0.0.1:0", quad, sensors).unwrap();
    let mut cfg = StandinConfig::instance(0);
    cfg.mavlink_addr = "127.0.0.1:0".parse().unwrap();
    cfg.physics_addr = backend.local_addr().unwrap();
    let fc = standin::spawn(cfg).unwrap();
    let b = BlockingBridge::connect(
        &format!("tcpout:{}", fc.mavlink_addr),
        BridgeConfig {
            nav_format,
            ..Default::default()
        },
    )
    .unwrap();

    let now = Arc::new(AtomicU64::new(0));
    let airborne_at = Arc::new(AtomicU64::new(u64::MAX));
    let done = Arc::new(AtomicBool::new(false));
    let mission = {
        let (b, now, airborne_at, done) =
            (b.clone(), now.clone(), airborne_at.clone(), done.clone());
        std::thread::spawn(move || -> Result<(), String> {
            let r = (|| {
                for (k, v) in [
                    ("VISO_TYPE", 1.0),
                    ("EK3_SRC1_POSXY", 6.0),
                    ("EK3_SRC1_VELXY", 6.0),
                    ("EK3_SRC1_POSZ", 6.0),
                    ("EK3_SRC1_VELZ", 6.0),
                    ("EK3_SRC1_YAW", 6.0),
                    ("GPS1_TYPE", 0.0),
                ] {
                    b.set_param(k, v)?;
                }
                b.set_origin(51.5, -0.125, 20.0)?;
                while now.load(Ordering::SeqCst) < 2_000_000 {
                    std::thread::sleep(Duration::from_millis(1));
                }
                b.set_mode(CopterMode::Guided)?;
                b.arm()?;
                b.takeoff(1.2)?;
                airborne_at.store(now.load(Ordering::SeqCst), Ordering::SeqCst);
                Ok::<(), bridge::BridgeError>(())
            })();
            done.store(true, Ordering::SeqCst);
            r.map_err(|e| e.to_string())
        })
    };

    let mut next_nav = 0u64;
    let mut hold = Vec::new();
    loop {
        let step = backend
            .step_deferred(Duration::from_secs(10))
            .unwrap()
            .expect("the stand-in keeps stepping");
        let st = step.state;
        let t = st.t_us;
        now.store(t, Ordering::SeqCst);
        if t >= next_nav {
            next_nav = t + 33_333;
            let pose = Isometry3::from_parts(Translation3::from(st.position - home), st.attitude);
            let est = nav_in_mavlink_frames(t, &pose, &st.velocity);
            b.send_nav(&est, t).unwrap();
        }
        b.advance(t).unwrap();
        backend.answer_with_link_bytes(b.bytes_sent()).unwrap();
        let a = airborne_at.load(Ordering::SeqCst);
        if a != u64::MAX && t > a + 10_000_000 {
            // Hold phase: 10 s after take-off, for 60 s. Set-point: home xy, 1.2 m up.
            let e = st.position - home - nalgebra::Vector3::new(0.0, 0.0, 1.2);
            hold.push((t, e.norm()));
            if t > a + 70_000_000 {
                break;
            }
        }
        if done.load(Ordering::SeqCst) && a == u64::MAX {
            break;
        }
        assert!(t < 120_000_000, "mission never got airborne");
    }
    mission.join().unwrap().unwrap();
    b.close();
    fc.stop();
    let _ = backend.step_deferred(Duration::from_millis(200));
    let _ = backend.answer();
    assert!(!hold.is_empty(), "never reached the hold phase");
    hold
}

fn rms(e: &[(u64, f64)]) -> f64 {
    (e.iter().map(|x| x.1 * x.1).sum::<f64>() / e.len() as f64).sqrt()
}

#[test]
fn standin_takes_off_to_1_2_m_and_holds_on_truth_nav() {
    let hold = fly(&office_hover(), NavFormat::VisionPosition);
    let (r, worst) = (rms(&hold), hold.iter().map(|x| x.1).fold(0.0, f64::max));
    println!(
        "hold: {} samples, RMS {r:.4} m, max {worst:.4} m",
        hold.len()
    );
    assert!(r < 0.05, "hold RMS {r:.4} m (max {worst:.4} m)");
}

#[test]
fn standin_recovers_from_a_wind_gust() {
    let mut scene = office_hover();
    // A 4 m/s gust from the west, rising and falling over 3 s, 30 s into the flight.
    scene.faults.push(scenes::Fault::Gust {
        at: 30.0,
        duration: Some(3.0),
        velocity: [4.0, 0.0, 0.0],
    });
    let hold = fly(&scene, NavFormat::VisionPosition);
    let during: Vec<_> = hold
        .iter()
        .filter(|x| (30_000_000..36_000_000).contains(&x.0))
        .copied()
        .collect();
    let after: Vec<_> = hold.iter().filter(|x| x.0 >= 41_000_000).copied().collect();
    let peak = during.iter().map(|x| x.1).fold(0.0, f64::max);
    let (r_after, worst_after) = (rms(&after), after.iter().map(|x| x.1).fold(0.0, f64::max));
    println!(
        "gust: peak {peak:.3} m; from 8 s after it: RMS {r_after:.4} m, max {worst_after:.4} m"
    );
    assert!(
        peak > 0.05,
        "the gust should push the drone measurably (peak {peak:.3} m)"
    );
    assert!(
        r_after < 0.05 && worst_after < 0.10,
        "no recovery: RMS {r_after:.4} m, max {worst_after:.4} m"
    );
}

#[test]
fn standin_holds_on_truth_nav_sent_as_odometry() {
    let hold = fly(&office_hover(), NavFormat::Odometry);
    let (r, worst) = (rms(&hold), hold.iter().map(|x| x.1).fold(0.0, f64::max));
    println!("odometry hold: RMS {r:.4} m, max {worst:.4} m");
    assert!(r < 0.05, "hold RMS {r:.4} m (max {worst:.4} m)");
}
