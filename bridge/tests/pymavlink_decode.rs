//! Every MAVLink message the bridge sends decodes in pymavlink with the same field values:
//! the bridge talks to a real TCP socket on loopback, the bytes are captured, and
//! `decode_mavlink.py` (pymavlink 2.4 from the venv) checks them against what was sent.

use std::io::Read;
use std::net::TcpListener;
use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use bridge::{Bridge, BridgeConfig, CopterMode, NavEstimate, NavFormat};
use serde_json::{Value, json};

fn python() -> PathBuf {
    if let Ok(p) = std::env::var("VOBENCH_PYTHON") {
        return p.into();
    }
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    assert!(
        venv.exists(),
        "no Python venv at {} (run ci/setup.sh, or set VOBENCH_PYTHON)",
        venv.display()
    );
    venv
}

/// Accept one connection, return everything it sent until it closes.
fn capture_server() -> (u16, std::thread::JoinHandle<Vec<u8>>) {
    let l = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = l.local_addr().unwrap().port();
    let h = std::thread::spawn(move || {
        let (mut s, _) = l.accept().unwrap();
        s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
        let mut all = Vec::new();
        s.read_to_end(&mut all).unwrap();
        all
    });
    (port, h)
}

fn nan_null(v: &[f32]) -> Value {
    Value::Array(
        v.iter()
            .map(|x| {
                if x.is_nan() {
                    Value::Null
                } else {
                    json!(*x as f64)
                }
            })
            .collect(),
    )
}

fn estimate() -> NavEstimate {
    let h = 0.3f32;
    let mut e = NavEstimate::new(
        12_345_678,
        [1.25, -2.5, -1.2],
        [0.5, 0.25, -0.125],
        [h.cos(), 0.0, 0.0, h.sin()],
    )
    .with_pose_sigma(0.05, 0.02)
    .with_velocity_sigma(0.1);
    e.rates_frd = [0.01, -0.02, 0.03];
    e.reset_counter = 3;
    e.quality = 87;
    e
}

#[test]
fn pymavlink_decodes_every_message_the_bridge_sends() {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut expected = Vec::new();
    let mut capture = Vec::new();
    for format in [NavFormat::VisionPosition, NavFormat::Odometry] {
        let (port, server) = capture_server();
        rt.block_on(async {
            let cfg = BridgeConfig {
                nav_format: format,
                ack_timeout: Duration::from_millis(30),
                attempts: 1,
                ..Default::default()
            };
            let b = Bridge::connect(&format!("tcpout:127.0.0.1:{port}"), cfg)
                .await
                .unwrap();
            b.advance(0).await.unwrap(); // heartbeat
            let e = estimate();
            assert_eq!(
                b.send_nav(&e, e.time_usec).await.unwrap(),
                bridge::NavOutcome::Sent
            );
            if format == NavFormat::VisionPosition {
                // Nobody answers: each call sends once and times out; we only want the bytes.
                assert!(b.set_param("VISO_TYPE", 1.0).await.is_err());
                assert!(b.get_param("EK3_SRC1_POSXY").await.is_err());
                assert!(b.set_origin(51.5, -0.125, 20.0).await.is_err());
                assert!(b.set_mode(CopterMode::Guided).await.is_err());
                assert!(b.arm().await.is_err());
                assert!(b.takeoff(1.2).await.is_err());
                b.goto_ned([1.0, 2.0, -1.2], 0.5).await.unwrap();
            }
            b.close();
            drop(b);
            // Let the runtime's reader task release the socket.
            tokio::time::sleep(Duration::from_millis(100)).await;
        });
        capture.extend(server.join().unwrap());
        let e = estimate();
        let (src_sys, src_comp) = (1, 197);
        let mut push = |t: &str, f: Value| {
            expected.push(
                json!({"type": t, "srcSystem": src_sys, "srcComponent": src_comp, "fields": f}),
            )
        };
        push(
            "HEARTBEAT",
            json!({"type": 18, "autopilot": 8, "mavlink_version": 3}),
        );
        match format {
            NavFormat::VisionPosition => {
                let [roll, pitch, yaw] = [0.0, 0.0, 0.6f32];
                push(
                    "VISION_POSITION_ESTIMATE",
                    json!({
                    "usec": 12_345_678, "x": 1.25, "y": -2.5, "z": -1.2, "roll": roll, "pitch": pitch, "yaw": yaw,
                    "covariance": nan_null(&e.pose_covariance), "reset_counter": 3}),
                );
                push(
                    "VISION_SPEED_ESTIMATE",
                    json!({"usec": 12_345_678, "x": 0.5, "y": 0.25, "z": -0.125,
                    "covariance": [0.01, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.01], "reset_counter": 3}),
                );
                push(
                    "PARAM_SET",
                    json!({"param_id": "VISO_TYPE", "param_value": 1.0, "target_system": 1, "target_component": 1, "param_type": 9}),
                );
                push(
                    "PARAM_REQUEST_READ",
                    json!({"param_id": "EK3_SRC1_POSXY", "param_index": -1, "target_system": 1}),
                );
                push(
                    "SET_GPS_GLOBAL_ORIGIN",
                    json!({"latitude": 515_000_000, "longitude": -1_250_000, "altitude": 20_000, "target_system": 1}),
                );
                push(
                    "COMMAND_LONG",
                    json!({"command": 176, "param1": 1.0, "param2": 4.0, "target_system": 1, "target_component": 1}),
                );
                push("COMMAND_LONG", json!({"command": 400, "param1": 1.0}));
                push(
                    "COMMAND_LONG",
                    json!({"command": 22, "param7": 1.2, "param4": null}),
                );
                push(
                    "SET_POSITION_TARGET_LOCAL_NED",
                    json!({"x": 1.0, "y": 2.0, "z": -1.2, "yaw": 0.5, "coordinate_frame": 1, "type_mask": 0x9F8}),
                );
            }
            NavFormat::Odometry => {
                // Velocity NED (0.5, 0.25, −0.125) seen from a body yawed 0.6 rad: FRD.
                let (s, c) = 0.6f32.sin_cos();
                let (vx, vy) = (0.5 * c + 0.25 * s, -0.5 * s + 0.25 * c);
                let h = 0.3f32;
                push(
                    "ODOMETRY",
                    json!({
                    "time_usec": 12_345_678, "x": 1.25, "y": -2.5, "z": -1.2, "q": [h.cos(), 0.0, 0.0, h.sin()],
                    "vx": vx, "vy": vy, "vz": -0.125, "rollspeed": 0.01, "pitchspeed": -0.02, "yawspeed": 0.03,
                    "frame_id": 20, "child_frame_id": 12, "reset_counter": 3, "estimator_type": 3, "quality": 87,
                    "pose_covariance": nan_null(&e.pose_covariance)}),
                );
            }
        }
    }
    let cap = dir.path().join("capture.bin");
    let exp = dir.path().join("expected.json");
    std::fs::write(&cap, &capture).unwrap();
    std::fs::write(&exp, serde_json::to_string_pretty(&expected).unwrap()).unwrap();
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/decode_mavlink.py");
    let out = Command::new(python())
        .arg(&script)
        .arg(&cap)
        .arg(&exp)
        .output()
        .expect("running the pymavlink checker");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{text}");
    assert!(out.status.success(), "pymavlink check failed:\n{text}");
    assert!(text.contains("0 mismatches"), "{text}");
}
