//! The bridge against the stand-in flight controller, over real MAVLink on loopback TCP:
//! parameter sets that are refused or never answered fail clearly after their timeout, and
//! the stand-in refuses to arm without fresh external nav, as ArduPilot does.
//!
//! The physics here is a JSON-SITL server for a vehicle resting on the floor: these tests
//! never leave the ground, so it answers each servo packet with the at-rest state (level,
//! zero velocity, 1 g on the accelerometer) and sim time advancing 1/1200 s per frame.

use std::net::UdpSocket;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use bridge::{BlockingBridge, BridgeConfig, BridgeError, CopterMode, NavEstimate};
use sim::standin::{self, StandinConfig};

struct Floor {
    addr: std::net::SocketAddr,
    now_us: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    join: Option<std::thread::JoinHandle<()>>,
}

impl Floor {
    fn start() -> Floor {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(100)))
            .unwrap();
        let addr = sock.local_addr().unwrap();
        let now_us = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (n2, s2) = (now_us.clone(), stop.clone());
        let join = std::thread::spawn(move || {
            let mut buf = [0u8; 128];
            let mut frame: u64 = 0;
            while !s2.load(Ordering::SeqCst) {
                let Ok((n, from)) = sock.recv_from(&mut buf) else {
                    continue;
                };
                assert_eq!(n, 40, "servo packet length");
                assert_eq!(u16::from_le_bytes([buf[0], buf[1]]), 18458, "servo magic");
                frame += 1;
                let t = frame as f64 / 1200.0;
                n2.store((t * 1e6).round() as u64, Ordering::SeqCst);
                let json = format!(
                    "\n{{\"timestamp\":{t:.6},\"imu\":{{\"gyro\":[0,0,0],\"accel_body\":[0,0,-9.80665]}},\"position\":[0,0,0],\"velocity\":[0,0,0],\"quaternion\":[1,0,0,0]}}\n"
                );
                sock.send_to(json.as_bytes(), from).unwrap();
                // About 4× real time, so the test's wall-clock loop can stream at sim rates.
                std::thread::sleep(Duration::from_micros(200));
            }
        });
        Floor {
            addr,
            now_us,
            stop,
            join: Some(join),
        }
    }
}

impl Drop for Floor {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        if let Some(j) = self.join.take() {
            let _ = j.join();
        }
    }
}

fn start() -> (Floor, standin::StandinHandle, BlockingBridge) {
    let floor = Floor::start();
    let mut cfg = StandinConfig::instance(0);
    cfg.mavlink_addr = "127.0.0.1:0".parse().unwrap();
    cfg.physics_addr = floor.addr;
    cfg.client_timeout = Duration::from_secs(10);
    let fc = standin::spawn(cfg).unwrap();
    let b = BlockingBridge::connect(
        &format!("tcpout:{}", fc.mavlink_addr),
        BridgeConfig {
            ack_timeout: Duration::from_millis(300),
            attempts: 2,
            ..Default::default()
        },
    )
    .unwrap();
    b.wait_heartbeat(Duration::from_secs(5)).unwrap();
    (floor, fc, b)
}

fn stop(floor: Floor, fc: standin::StandinHandle, b: BlockingBridge) {
    b.close();
    fc.stop();
    let report = fc.join().unwrap();
    assert!(report.identity.contains("stand-in"), "{report:?}");
    drop(floor);
}

#[test]
fn refused_and_unanswered_parameter_sets_fail_clearly_after_their_timeout() {
    let (floor, fc, b) = start();
    b.set_param("VISO_DELAY_MS", 50.0).unwrap();
    assert_eq!(b.get_param("VISO_DELAY_MS").unwrap(), 50.0);

    let e = b.set_param("VISO_DELAY_MS", 400.0).unwrap_err();
    assert!(
        matches!(
            e,
            BridgeError::ParamRefused {
                wanted: 400.0,
                got: 50.0,
                ..
            }
        ),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        "parameter VISO_DELAY_MS: the flight controller refused 400 and kept 50"
    );

    let t0 = Instant::now();
    let e = b.set_param("NO_SUCH_PARAM", 1.0).unwrap_err();
    let waited = t0.elapsed();
    assert!(
        matches!(e, BridgeError::Timeout { attempts: 2, .. }),
        "{e:?}"
    );
    assert!(
        e.to_string()
            .contains("setting parameter NO_SUCH_PARAM = 1: no answer"),
        "{e}"
    );
    assert!(
        waited >= Duration::from_millis(600) && waited < Duration::from_secs(3),
        "{waited:?}"
    );
    stop(floor, fc, b);
}

#[test]
fn the_standin_refuses_to_arm_without_fresh_external_nav() {
    let (floor, fc, b) = start();
    for (k, v) in [
        ("VISO_TYPE", 1.0),
        ("EK3_SRC1_POSXY", 6.0),
        ("EK3_SRC1_VELXY", 6.0),
        ("EK3_SRC1_POSZ", 6.0),
        ("EK3_SRC1_YAW", 6.0),
        ("GPS1_TYPE", 0.0),
    ] {
        b.set_param(k, v).unwrap();
    }
    // No origin yet: ArduPilot's "Need Position Estimate".
    let e = b.arm().unwrap_err();
    assert!(e.to_string().contains("Need Position Estimate"), "{e}");
    b.set_origin(51.5, -0.125, 20.0).unwrap();
    // Origin, but no external nav.
    let e = b.arm().unwrap_err();
    assert!(matches!(e, BridgeError::CommandRejected { .. }), "{e:?}");
    assert!(e.to_string().contains("VisOdom: not healthy"), "{e}");

    // Stream the vehicle's true (resting) pose at 30 Hz of sim time for 1 s of sim time.
    let stream = |b: &BlockingBridge, secs: f64| {
        let start = floor.now_us.load(Ordering::SeqCst);
        let mut next = start;
        let deadline = Instant::now() + Duration::from_secs(20);
        loop {
            let now = floor.now_us.load(Ordering::SeqCst);
            if now >= start + (secs * 1e6) as u64 {
                break;
            }
            assert!(Instant::now() < deadline, "sim time stalled at {now} µs");
            if now >= next {
                let est = NavEstimate::new(now, [0.0; 3], [0.0; 3], [1.0, 0.0, 0.0, 0.0]);
                b.send_nav(&est, now).unwrap();
                next = now + 33_333;
            }
            b.advance(now).unwrap();
            std::thread::sleep(Duration::from_micros(500));
        }
    };
    stream(&b, 1.0);
    b.set_mode(CopterMode::Guided).unwrap();
    b.arm().unwrap();
    b.disarm().unwrap();

    // Stop the stream: 300 ms of sim time later the check fails again.
    let t = floor.now_us.load(Ordering::SeqCst);
    let deadline = Instant::now() + Duration::from_secs(10);
    while floor.now_us.load(Ordering::SeqCst) < t + 400_000 {
        assert!(Instant::now() < deadline);
        std::thread::sleep(Duration::from_millis(1));
    }
    let e = b.arm().unwrap_err();
    assert!(e.to_string().contains("VisOdom: not healthy"), "{e}");
    stop(floor, fc, b);
}
