//! The JSON SITL backend on loopback, driven exactly as ArduPilot SITL drives it: servo
//! packets from a UDP client, JSON lines back, against the real MuJoCo physics.

mod physics_common;

use std::net::UdpSocket;
use std::time::Duration;

use nalgebra::Vector3;
use physics_common::{hovering, quad, room};
use sim::frames;
use sim::physics::GRAVITY;
use sim::sensors::Sensors;
use sim::sitl_json::{ServoPacket, SitlJsonBackend};

const WAIT: Duration = Duration::from_secs(5);

fn sitl() -> UdpSocket {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(WAIT)).unwrap();
    s
}

fn packet(frame_count: u32, pwm: u16, channels: usize) -> Vec<u8> {
    let mut p = [1000u16; 32];
    p[..4].fill(pwm);
    ServoPacket {
        frame_rate: 1200,
        frame_count,
        channels,
        pwm: p,
    }
    .encode()
}

fn answer(sock: &UdpSocket) -> (String, serde_json::Value) {
    let mut buf = [0u8; 2048];
    let n = sock.recv(&mut buf).expect("an answer within 5 s");
    let text = String::from_utf8(buf[..n].to_vec()).unwrap();
    assert!(text.starts_with('\n') && text.ends_with('\n'), "{text:?}");
    let v = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));
    (text, v)
}

fn vec3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

#[test]
fn a_servo_packet_gets_a_json_line_matching_the_physics_in_ned() {
    let s = room("", "");
    let q = hovering(&s, [1.0, 2.0, 1.5]);
    let home = q.start().position;
    let hover = q.hover_pwm().round() as u16;
    let mut be = SitlJsonBackend::bind("127.0.0.1:0", q, Sensors::for_scenario(&s, 1)).unwrap();
    let sock = sitl();
    let addr = be.local_addr().unwrap();
    let mut last_t = 0.0;
    for frame in 0..50u32 {
        sock.send_to(&packet(frame, hover, 16), addr).unwrap();
        let step = be.serve_step(WAIT).unwrap().expect("a step");
        let (text, v) = answer(&sock);
        assert!(!text.contains(' '), "compact JSON: {text}");
        let st = step.state;
        let t = v["timestamp"].as_f64().unwrap();
        // (serde_json's default float parsing may differ from the printed value in the last bit)
        assert!(
            (t - st.t_us as f64 * 1e-6).abs() < 1e-15,
            "{t} vs {}",
            st.t_us
        );
        assert!(
            t > last_t && t - last_t < 0.001,
            "steps of 1/1200 s: {last_t} → {t}"
        );
        last_t = t;
        let pos = vec3(&v["position"]);
        assert!((pos - frames::enu_to_ned(st.position - home)).norm() < 1e-12);
        let vel = vec3(&v["velocity"]);
        assert!((vel - frames::enu_to_ned(st.velocity)).norm() < 1e-12);
        let q = &v["quaternion"];
        let q = frames::quat_from_wxyz([0, 1, 2, 3].map(|i| q[i].as_f64().unwrap()));
        assert!(q.angle_to(&frames::att_enu_flu_to_ned_frd(st.attitude)) < 1e-9);
        let accel = vec3(&v["imu"]["accel_body"]);
        assert!((accel - frames::flu_to_frd(step.readings.imu.accel)).norm() < 1e-12);
        // Hovering level: the accelerometer reads about −g on FRD z, the gyro about 0.
        assert!(
            (accel - Vector3::new(0.0, 0.0, -GRAVITY)).norm() < 0.3,
            "{accel}"
        );
        assert!(vec3(&v["imu"]["gyro"]).norm() < 0.05);
        let rng = v["rng_1"].as_f64().unwrap();
        assert!((rng - 1.5).abs() < 0.05, "rangefinder {rng}");
    }
    // Started at home, 1.5 m up: NED down is 0 there (home is the start pose).
    assert_eq!(be.stats().steps, 50);
    assert_eq!(be.stats().malformed, 0);
}

#[test]
fn a_resent_frame_gets_the_same_answer_without_stepping() {
    let s = room("", "");
    let mut be =
        SitlJsonBackend::bind("127.0.0.1:0", quad(&s, None), Sensors::for_scenario(&s, 1)).unwrap();
    let sock = sitl();
    let addr = be.local_addr().unwrap();
    for frame in 0..3 {
        sock.send_to(&packet(frame, 1000, 16), addr).unwrap();
        be.serve_step(WAIT).unwrap().unwrap();
        answer(&sock);
    }
    let t_before = be.quad().state().t_us;
    sock.send_to(&packet(2, 1000, 16), addr).unwrap();
    let (first, _) = {
        // The resend is answered inside serve_step, which then waits on for a new frame.
        assert!(be.serve_step(Duration::from_millis(100)).unwrap().is_none());
        answer(&sock)
    };
    assert_eq!(be.quad().state().t_us, t_before, "no step for a resend");
    assert_eq!(be.stats().resends, 1);
    sock.send_to(&packet(2, 1000, 16), addr).unwrap();
    assert!(be.serve_step(Duration::from_millis(100)).unwrap().is_none());
    let (second, _) = answer(&sock);
    assert_eq!(first, second);
}

#[test]
fn frame_count_back_to_zero_restarts_the_physics() {
    let s = room("", "");
    let mut be =
        SitlJsonBackend::bind("127.0.0.1:0", quad(&s, None), Sensors::for_scenario(&s, 1)).unwrap();
    let sock = sitl();
    let addr = be.local_addr().unwrap();
    for frame in 0..1200 {
        sock.send_to(&packet(frame, 1600, 16), addr).unwrap();
        be.serve_step(WAIT).unwrap().unwrap();
        answer(&sock);
    }
    let (_, v) = answer_after(&mut be, &sock, 1200);
    assert!(vec3(&v["position"]).z < -0.2, "climbed: {}", v["position"]);
    sock.send_to(&packet(0, 1000, 16), addr).unwrap();
    let step = be.serve_step(WAIT).unwrap().unwrap();
    let (_, v) = answer(&sock);
    assert!(step.restarted);
    assert_eq!(be.stats().restarts, 1);
    assert!(
        v["timestamp"].as_f64().unwrap() < 0.001,
        "time back to one frame"
    );
    assert!(
        vec3(&v["position"]).norm() < 1e-3,
        "back home: {}",
        v["position"]
    );
}

fn answer_after(
    be: &mut SitlJsonBackend,
    sock: &UdpSocket,
    frame: u32,
) -> (String, serde_json::Value) {
    sock.send_to(&packet(frame, 1600, 16), be.local_addr().unwrap())
        .unwrap();
    be.serve_step(WAIT).unwrap().unwrap();
    answer(sock)
}

#[test]
fn malformed_packets_are_counted_and_ignored_and_32_channels_work() {
    let s = room("", "");
    let mut be =
        SitlJsonBackend::bind("127.0.0.1:0", quad(&s, None), Sensors::for_scenario(&s, 1)).unwrap();
    let sock = sitl();
    let addr = be.local_addr().unwrap();
    let good = packet(0, 1000, 32);
    sock.send_to(&good[..good.len() - 1], addr).unwrap(); // truncated
    sock.send_to(b"hello", addr).unwrap();
    sock.send_to(&[0u8; 40], addr).unwrap();
    sock.send_to(&good, addr).unwrap();
    let step = be.serve_step(WAIT).unwrap().expect("the good packet steps");
    assert_eq!(step.packet.channels, 32);
    assert_eq!(be.stats().malformed, 3);
    assert_eq!(be.stats().packets, 4);
    let (_, v) = answer(&sock);
    assert!(v["timestamp"].as_f64().unwrap() > 0.0);
    // Nothing else was answered.
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    assert!(sock.recv(&mut [0u8; 64]).is_err());
}

#[test]
fn without_a_rangefinder_there_is_no_rng_1_and_silence_times_out() {
    let mut s = room("", "");
    s.rangefinder = None;
    let mut be =
        SitlJsonBackend::bind("127.0.0.1:0", quad(&s, None), Sensors::for_scenario(&s, 1)).unwrap();
    let t = std::time::Instant::now();
    assert!(be.serve_step(Duration::from_millis(200)).unwrap().is_none());
    assert!(t.elapsed() < Duration::from_secs(1));
    let sock = sitl();
    sock.send_to(&packet(0, 1000, 16), be.local_addr().unwrap())
        .unwrap();
    be.serve_step(WAIT).unwrap().unwrap();
    let (_, v) = answer(&sock);
    assert!(v.get("rng_1").is_none(), "{v}");
}

#[test]
fn serve_hands_every_step_to_the_bench_and_reports_silence() {
    let s = room("", "");
    let mut be =
        SitlJsonBackend::bind("127.0.0.1:0", quad(&s, None), Sensors::for_scenario(&s, 1)).unwrap();
    let sock = sitl();
    let addr = be.local_addr().unwrap();
    for frame in 0..10 {
        sock.send_to(&packet(frame, 1000, 16), addr).unwrap();
    }
    let mut seen = Vec::new();
    let err = be
        .serve(Duration::from_millis(200), |step| {
            seen.push(step.packet.frame_count);
            true
        })
        .unwrap_err();
    assert_eq!(seen, (0..10).collect::<Vec<_>>());
    assert!(err.to_string().contains("stopped sending"), "{err}");
    // A bench that stops after a step gets control back at once.
    sock.send_to(&packet(10, 1000, 16), addr).unwrap();
    be.serve(Duration::from_secs(5), |_| false).unwrap();
    assert_eq!(be.stats().steps, 11);
}

#[test]
fn a_deferred_step_is_answered_only_when_the_bench_says_so() {
    let s = room("", "");
    let mut be =
        SitlJsonBackend::bind("127.0.0.1:0", quad(&s, None), Sensors::for_scenario(&s, 1)).unwrap();
    let sock = sitl();
    sock.send_to(&packet(0, 1000, 16), be.local_addr().unwrap())
        .unwrap();
    let step = be.step_deferred(WAIT).unwrap().expect("a step");
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    assert!(sock.recv(&mut [0u8; 512]).is_err(), "answered too early");
    be.answer().unwrap();
    sock.set_read_timeout(Some(WAIT)).unwrap();
    let (_, v) = answer(&sock);
    assert!((v["timestamp"].as_f64().unwrap() - step.state.t_us as f64 * 1e-6).abs() < 1e-15);
    be.answer().unwrap(); // nothing pending: a no-op
    sock.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    assert!(sock.recv(&mut [0u8; 512]).is_err());
}
