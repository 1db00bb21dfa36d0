//! Recording a run for the Rerun viewer: what the camera saw, which features the VO tracked,
//! where truth, VO and the flight controller parted ways, and every event, all on one
//! `sim_time` timeline.
//!
//! The commands open a [`Recorder`] from [`RerunArgs`]; when none is asked for there is no
//! recorder at all (an `Option`), so recording off costs nothing. The loop calls it at a few
//! points only: each frame with its VO estimate ([`frame::FrameLog`]); the rest — truth at its
//! full rate, the flight controller's belief, drift, events and the verdict — is logged from
//! the run's [`Recording`](crate::closed_loop::Recording) when the run ends ([`run`]). The
//! file embeds a default layout ([`layout`]), so it opens with the 3D view, the camera and
//! the plots side by side.
//!
//! Entities (world ENU, z up; bodies FLU; cameras x right, y down, z forward):
//!
//! ```text
//! world/scene/{floor,walls,ceiling,obstacles}/<owner>/<material>   Mesh3D (static)
//! world/lights                                   Points3D (static)
//! world/truth, world/vo, world/fc                Transform3D: true, VO and flight-controller body
//! <body>/camera                                  Pinhole; <body>/camera/image Image (L8)
//! <body>/camera/features/{inliers,outliers}      Points2D coloured by track age
//! <body>/camera/features/flow                    Arrows2D from the previous frame
//! world/trajectory/{truth,vo,fc}                 LineStrips3D (static, the whole run)
//! plots/…                                        Scalars: drift, VO error, NEES, quality, …
//! events                                         TextLog: faults, VO resets, modes, STATUSTEXT, verdict
//! ```

pub mod frame;
pub mod layout;
pub mod offline;
pub mod run;
mod sdk;
pub mod world;

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, anyhow};
use nalgebra::{Isometry3, Vector3};

pub use frame::FrameLog;
use sdk as rerun;

/// The one timeline every sample is logged on: simulated time (for `vobench vo`, the
/// sequence's own time stamps).
pub const SIM_TIME: &str = "sim_time";
pub const WORLD: &str = "world";
/// The true body pose.
pub const TRUTH: &str = "world/truth";
/// The VO's body pose.
pub const VO: &str = "world/vo";
/// The flight controller's belief (position only: LOCAL_POSITION_NED).
pub const FC: &str = "world/fc";
pub const TRAJECTORY: &str = "world/trajectory";
pub const PLOTS: &str = "plots";
pub const EVENTS: &str = "events";

/// How long finishing a recording may wait for its sink (a file, or a viewer over the network).
const FLUSH_TIMEOUT: Duration = Duration::from_secs(30);

/// Where a recording goes. At most one of the three.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct RerunArgs {
    /// Record to a Rerun file; open it with `rerun FILE.rrd` (rerun-sdk 0.36 from PyPI).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Stream the recording to a newly started Rerun viewer (`rerun` on PATH, or beside
    /// VOBENCH_PYTHON).
    #[arg(long, conflicts_with_all = ["rerun", "rerun_connect"])]
    pub rerun_spawn: bool,
    /// Stream the recording to a running Rerun viewer at ADDR (`HOST:PORT`, or a full
    /// `rerun+http://…/proxy` URL).
    #[arg(long, value_name = "ADDR", conflicts_with = "rerun")]
    pub rerun_connect: Option<String>,
}

impl RerunArgs {
    pub fn wanted(&self) -> bool {
        self.rerun.is_some() || self.rerun_spawn || self.rerun_connect.is_some()
    }

    /// What the recording goes to, for messages.
    pub fn target(&self) -> String {
        match (&self.rerun, &self.rerun_connect) {
            (Some(p), _) => p.display().to_string(),
            (None, Some(a)) => connect_url(a),
            (None, None) => "a new Rerun viewer".into(),
        }
    }
}

/// A recording being made. Cloning shares it (the loop and the command hold one each).
#[derive(Clone)]
pub struct Recorder {
    stream: rerun::RecordingStream,
    /// Where the run's local frame (home: the drone at rest, where truth and VO start) lies in
    /// the world, so the poses sit in the room's geometry.
    home: Vector3<f64>,
}

impl Recorder {
    /// Open the recording `args` ask for, with the default layout for a camera at `camera`;
    /// `None` when none is asked for.
    pub fn open(args: &RerunArgs, name: &str, camera: &str) -> Result<Option<Recorder>> {
        if !args.wanted() {
            return Ok(None);
        }
        let builder = rerun::RecordingStreamBuilder::new("vobench")
            .recording_name(name)
            .with_blueprint(layout::default_layout(camera));
        let stream = if let Some(path) = &args.rerun {
            check_writable(path)?;
            builder
                .save(path)
                .map_err(|e| anyhow!("--rerun {}: cannot write it: {e}", path.display()))?
        } else if let Some(addr) = &args.rerun_connect {
            let url = connect_url(addr);
            builder
                .connect_grpc_opts(url.clone())
                .map_err(|e| anyhow!("--rerun-connect {addr}: cannot connect to {url}: {e}"))?
        } else {
            let opts = rerun::SpawnOptions {
                executable_path: viewer_beside_python(),
                ..Default::default()
            };
            builder.spawn_opts(&opts).map_err(|e| {
                anyhow!(
                    "--rerun-spawn: cannot start the Rerun viewer ({e}); install rerun-sdk==0.36.3 \
                     (pip) so `rerun` is on PATH, or record with --rerun FILE.rrd"
                )
            })?
        };
        let rec = Recorder {
            stream,
            home: Vector3::zeros(),
        };
        rec.log_static(WORLD, &rerun::ViewCoordinates::RIGHT_HAND_Z_UP())?;
        Ok(Some(rec))
    }

    /// Open a recording of a closed-loop run of `scene`, with its room, lights and home.
    pub fn for_scene(args: &RerunArgs, scene: &scenes::Scenario) -> Result<Option<Recorder>> {
        let Some(rec) = Recorder::open(args, &scene.name, &format!("{TRUTH}/camera"))? else {
            return Ok(None);
        };
        world::log_world(&rec, &sim::world::World::from_scenario(scene))?;
        Ok(Some(rec.with_home(home_of(scene))))
    }

    /// Poses given in the run's local frame are shown shifted by `home` (world ENU).
    pub fn with_home(mut self, home: Vector3<f64>) -> Recorder {
        self.home = home;
        self
    }

    pub fn home(&self) -> Vector3<f64> {
        self.home
    }

    /// A local (home-frame) pose in world coordinates.
    pub fn in_world(&self, local: &Isometry3<f64>) -> Isometry3<f64> {
        let mut p = *local;
        p.translation.vector += self.home;
        p
    }

    /// Log `what` at sim time `t` seconds.
    pub fn log_at<A: rerun::AsComponents + ?Sized>(
        &self,
        t: f64,
        entity: impl Into<rerun::EntityPath>,
        what: &A,
    ) -> Result<()> {
        self.stream.set_duration_secs(SIM_TIME, t);
        self.stream.log(entity, what).context("rerun log")
    }

    /// Log `what` outside time (geometry, camera intrinsics, whole trajectories).
    pub fn log_static<A: rerun::AsComponents + ?Sized>(
        &self,
        entity: impl Into<rerun::EntityPath>,
        what: &A,
    ) -> Result<()> {
        self.stream.log_static(entity, what).context("rerun log")
    }

    /// A scalar at sim time `t`.
    pub fn scalar(&self, t: f64, entity: &str, v: f64) -> Result<()> {
        if v.is_finite() {
            self.log_at(t, entity, &rerun::Scalars::single(v))?;
        }
        Ok(())
    }

    /// A line in the event log at sim time `t`.
    pub fn event(&self, t: f64, level: &str, text: &str) -> Result<()> {
        self.log_at(t, EVENTS, &rerun::TextLog::new(text).with_level(level))
    }

    /// A body pose (home frame) at sim time `t`.
    pub fn pose(&self, t: f64, entity: &str, local: &Isometry3<f64>) -> Result<()> {
        self.log_at(t, entity, &transform(&self.in_world(local)))
    }

    /// Write everything out and close the sink (the file is complete after this).
    pub fn finish(&self) -> Result<()> {
        self.stream
            .flush_with_timeout(FLUSH_TIMEOUT)
            .map_err(|e| anyhow!("finishing the Rerun recording: {e}"))?;
        self.stream.disconnect();
        Ok(())
    }
}

/// Where the closed loop starts the drone (at rest on the floor at the origin) and so where
/// the truth's and the VO's local frames lie in the world.
fn home_of(scene: &scenes::Scenario) -> Vector3<f64> {
    let rest = scene
        .vehicle
        .resolve()
        .map_or(0.0, |v| sim::physics::Airframe::new(v).rest_height());
    Vector3::new(0.0, 0.0, rest + 1e-4)
}

/// A pose as Rerun's parent-from-child transform.
pub fn transform(p: &Isometry3<f64>) -> rerun::Transform3D {
    let t = p.translation.vector;
    let q = p.rotation.coords; // x, y, z, w
    rerun::Transform3D::from_translation_rotation(
        [t.x as f32, t.y as f32, t.z as f32],
        rerun::Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32]),
    )
}

pub fn point(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// `HOST:PORT` → the viewer's gRPC proxy URL; a full URL stays as it is.
fn connect_url(addr: &str) -> String {
    if addr.contains("://") {
        addr.to_string()
    } else {
        format!("rerun+http://{addr}/proxy")
    }
}

/// The `rerun` executable of the venv VOBENCH_PYTHON lives in, when there is one.
fn viewer_beside_python() -> Option<String> {
    let py = PathBuf::from(std::env::var_os("VOBENCH_PYTHON")?);
    let exe = py.parent()?.join("rerun");
    exe.is_file().then(|| exe.display().to_string())
}

/// The file sink opens its file on another thread; say at once, and clearly, when it cannot.
fn check_writable(path: &Path) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| {
            format!(
                "--rerun {}: cannot create its folder {}",
                path.display(),
                dir.display()
            )
        })?;
    }
    if path.is_dir() {
        anyhow::bail!(
            "--rerun {}: is a folder; give a file name such as run.rrd",
            path.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn connect_addresses_become_proxy_urls() {
        assert_eq!(
            connect_url("127.0.0.1:9876"),
            "rerun+http://127.0.0.1:9876/proxy"
        );
        assert_eq!(
            connect_url("rerun+http://host:1/proxy"),
            "rerun+http://host:1/proxy"
        );
    }
}
