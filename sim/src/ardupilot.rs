//! ArduPilot SITL as the flight controller: the real one, in the slot the stand-in fills where
//! it is not installed. `arducopter --model JSON` is started as a child process in a working
//! folder of its own (it writes `eeprom.bin` and logs there), on ports of its own, as the
//! physics backend's UDP client; the bench connects to its MAVLink TCP server.
//!
//! What ARDUPILOT.md says the bench must respect: SITL waits for the MAVLink client before its
//! main loop starts; `-I N` moves its ports by 10·N; `--sim-port-out` must come before
//! `--model` (the model is built when that option is read); SIGTERM does not stop it once the
//! physics stops answering, so it is killed by its own PID.

use std::fs::File;
use std::net::{SocketAddr, TcpListener};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The SITL vehicle's parameters that make a JSON-physics quad armable without a GCS
/// calibration, as ArduPilot's own autotest defaults (`Tools/autotest/default_params/copter.parm`)
/// set them: X quad, calibrated RC, accelerometers and compass.
const SITL_BASE_PARAMS: &[(&str, f32)] = &[
    ("FRAME_CLASS", 1.0),
    ("FRAME_TYPE", 1.0),
    ("FS_THR_ENABLE", 1.0),
    ("COMPASS_OFS_X", 5.0),
    ("COMPASS_OFS_Y", 13.0),
    ("COMPASS_OFS_Z", -18.0),
    ("COMPASS_OFS2_X", 5.0),
    ("COMPASS_OFS2_Y", 13.0),
    ("COMPASS_OFS2_Z", -18.0),
    ("COMPASS_OFS3_X", 5.0),
    ("COMPASS_OFS3_Y", 13.0),
    ("COMPASS_OFS3_Z", -18.0),
    ("INS_ACCOFFS_X", 0.001),
    ("INS_ACCOFFS_Y", 0.001),
    ("INS_ACCOFFS_Z", 0.001),
    ("INS_ACCSCAL_X", 1.001),
    ("INS_ACCSCAL_Y", 1.001),
    ("INS_ACCSCAL_Z", 1.001),
    ("INS_ACC2OFFS_X", 0.001),
    ("INS_ACC2OFFS_Y", 0.001),
    ("INS_ACC2OFFS_Z", 0.001),
    ("INS_ACC2SCAL_X", 1.001),
    ("INS_ACC2SCAL_Y", 1.001),
    ("INS_ACC2SCAL_Z", 1.001),
    ("SIM_BARO_RND", 0.0),
    // The JSON state carries one IMU (SITL derives its second from it): one EKF core on it.
    ("EK3_IMU_MASK", 1.0),
    // Telemetry on the bench's link (SERIAL0, whose rates are MAV1_*; SR0_* before 4.7): LOCAL_POSITION_NED, ATTITUDE, EKF status. Not
    // streamed at all unless asked for.
    ("MAV1_POSITION", 10.0),
    ("MAV1_EXTRA1", 10.0),
    ("MAV1_EXTRA3", 2.0),
    ("MAV1_EXT_STAT", 2.0),
    ("BATT_MONITOR", 4.0),
];

#[derive(Debug, thiserror::Error)]
pub enum ArduPilotError {
    #[error(
        "ArduPilot SITL binary {0} not found: build ArduCopter SITL (`./waf configure --board sitl && ./waf copter` in an ArduPilot checkout) and pass build/sitl/bin/arducopter with --sitl or ARDUPILOT_SITL"
    )]
    NoBinary(PathBuf),
    #[error("ArduPilot SITL: {0}")]
    Io(String),
    #[error(
        "ArduPilot SITL exited ({status}) before the bench could connect; its last output:\n{tail}"
    )]
    Died { status: String, tail: String },
    #[error(
        "ArduPilot SITL opened no MAVLink port {addr} within {after:?}; its last output:\n{tail}"
    )]
    NoPort {
        addr: SocketAddr,
        after: Duration,
        tail: String,
    },
}

/// How to start SITL for one run.
#[derive(Debug, Clone)]
pub struct ArduPilotConfig {
    /// The `arducopter` binary.
    pub binary: PathBuf,
    /// Its working folder (created; `eeprom.bin`, logs and `arducopter.log` go there).
    pub workdir: PathBuf,
    /// The JSON physics backend's UDP port on 127.0.0.1 (SITL sends servo packets there).
    pub physics_port: u16,
    /// Parameters on top of [`SITL_BASE_PARAMS`] (written into its `--defaults` file).
    pub params: Vec<(String, f32)>,
    /// Home as latitude, longitude (deg), altitude (m) and heading (deg).
    pub home: (f64, f64, f64, f64),
    /// How long to wait for its MAVLink port.
    pub start_timeout: Duration,
}

/// A running SITL process; killed when dropped.
pub struct ArduPilotHandle {
    /// Its MAVLink TCP server (connect with `tcpout:{mavlink_addr}`).
    pub mavlink_addr: SocketAddr,
    pub instance: u16,
    child: Option<Child>,
    log: PathBuf,
}

/// An instance number whose MAVLink port (5760 + 10·N) is free now, starting from `hint`, so
/// parallel runs do not collide.
pub fn free_instance(hint: u16) -> Option<u16> {
    (0..200u16)
        .map(|k| (hint + k) % 200)
        .find(|&n| TcpListener::bind(("0.0.0.0", 5760 + 10 * n)).is_ok())
}

/// The `--defaults` file: base SITL parameters, then the run's own (later lines win).
pub fn defaults_file(params: &[(String, f32)]) -> String {
    let mut s = String::from("# written by vobench for one SITL run\n");
    for (k, v) in SITL_BASE_PARAMS {
        s.push_str(&format!("{k} {v}\n"));
    }
    for (k, v) in params {
        s.push_str(&format!("{k} {v}\n"));
    }
    s
}

/// Start SITL and wait until it has bound its MAVLink port. The bench then connects; SITL's
/// main loop starts on that connection.
pub fn spawn(cfg: &ArduPilotConfig) -> Result<ArduPilotHandle, ArduPilotError> {
    if !cfg.binary.is_file() {
        return Err(ArduPilotError::NoBinary(cfg.binary.clone()));
    }
    let io = |what: &str, e: std::io::Error| ArduPilotError::Io(format!("{what}: {e}"));
    std::fs::create_dir_all(&cfg.workdir).map_err(|e| io("creating its folder", e))?;
    let defaults = cfg.workdir.join("vobench.parm");
    std::fs::write(&defaults, defaults_file(&cfg.params))
        .map_err(|e| io("writing its defaults", e))?;
    let log = cfg.workdir.join("arducopter.log");
    let out = File::create(&log).map_err(|e| io("creating its log", e))?;
    let err = out.try_clone().map_err(|e| io("creating its log", e))?;
    let hint = (cfg.physics_port % 200).max(1);
    let instance =
        free_instance(hint).ok_or_else(|| ArduPilotError::Io("no free MAVLink port".into()))?;
    let binary = std::fs::canonicalize(&cfg.binary).map_err(|e| io("finding the binary", e))?;
    let (lat, lon, alt, hdg) = cfg.home;
    let child = Command::new(binary)
        .current_dir(&cfg.workdir)
        .arg("-I")
        .arg(instance.to_string())
        .args(["--sim-address", "127.0.0.1"])
        .arg("--sim-port-out")
        .arg(cfg.physics_port.to_string())
        .args(["--model", "JSON"])
        .args(["--speedup", "100"])
        .arg("--home")
        .arg(format!("{lat},{lon},{alt},{hdg}"))
        .arg("--defaults")
        .arg(&defaults)
        .arg("-w")
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .spawn()
        .map_err(|e| io("starting it", e))?;
    let mut handle = ArduPilotHandle {
        mavlink_addr: SocketAddr::from(([127, 0, 0, 1], 5760 + 10 * instance)),
        instance,
        child: Some(child),
        log,
    };
    handle.wait_for_port(cfg.start_timeout)?;
    Ok(handle)
}

impl ArduPilotHandle {
    /// Poll until SITL has bound its MAVLink port (binding it ourselves then fails), or it died.
    fn wait_for_port(&mut self, timeout: Duration) -> Result<(), ArduPilotError> {
        let start = std::time::Instant::now();
        loop {
            if let Some(status) = self.exited() {
                return Err(ArduPilotError::Died {
                    status,
                    tail: self.tail(20),
                });
            }
            if TcpListener::bind(("0.0.0.0", self.mavlink_addr.port())).is_err() {
                return Ok(());
            }
            if start.elapsed() > timeout {
                return Err(ArduPilotError::NoPort {
                    addr: self.mavlink_addr,
                    after: timeout,
                    tail: self.tail(20),
                });
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// `Some(status)` once the process has ended.
    pub fn exited(&mut self) -> Option<String> {
        let child = self.child.as_mut()?;
        match child.try_wait() {
            Ok(Some(s)) => Some(s.to_string()),
            Ok(None) => None,
            Err(e) => Some(format!("unknown ({e})")),
        }
    }

    /// The last `n` lines of its console output.
    pub fn tail(&self, n: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }

    /// Kill it (SIGKILL, by its PID: see the module note); returns its last output lines.
    pub fn finish(mut self) -> String {
        self.kill();
        self.tail(20)
    }

    fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for ArduPilotHandle {
    fn drop(&mut self) {
        self.kill();
    }
}
