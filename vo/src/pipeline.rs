//! The VO pipeline: tracks from the frontend (KLT or ORB, see [`crate::frontend`]) →
//! (initialisation by five-point RANSAC | tracking by P3P-RANSAC against a small local map) →
//! keyframes with triangulation and a local bundle adjustment over the last keyframes
//! (`window`) → scale → per-frame estimate.
//!
//! The map is the set of live tracks that carry a triangulated point: a landmark lives as long as
//! the frontend keeps its track, which is what a "small local map" is for a front-facing indoor
//! camera. When the geometry stops supporting a pose (too few or badly spread inliers, no texture,
//! darkness) the VO says so — quality 0 and inflated covariance — and re-initialises from the last
//! pose, counting the reset.

use nalgebra::{Isometry3, Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::VoError;
use crate::bundle::BundleParams;
use crate::camera::CameraIntrinsics;
use crate::fast::{Corner, FastParams, Grid};
use crate::frontend::{Features, Frontend};
use crate::image::ImageView;
use crate::imu_scale::ImuScale;
use crate::klt::KltParams;
use crate::orb::{Descriptor, OrbParams, TrackQuery};
use crate::pnp::{PoseCw, RotationPrior, pnp_ransac_with_prior};
use crate::pyramid::Pyramid;
use crate::ransac::{RelativePose, essential_ransac, rotation_ransac, translation_ransac};
use crate::scale::{
    FitSource, FloorFit, HeightScale, most_certain_fit, scale_doubt_after, scale_sample,
};
use crate::scale_filter::{FrameMotion, ScaleFilter};
use crate::triangulate::{parallax, reprojection_error2, triangulate};
use crate::window::KeyframeWindow;

/// Everything the VO needs to know up front.
#[derive(Clone, Debug)]
pub struct VoConfig {
    pub camera: CameraIntrinsics,
    /// Pose of the camera in the body frame (camera: x right, y down, z forward).
    pub body_from_camera: Isometry3<f64>,
    /// Direction of the rangefinder beam in the body frame (unit; body z up → (0, 0, −1)).
    pub rangefinder_dir_body: Vector3<f64>,
    pub max_features: usize,
    /// Grid cell side in pixels; one feature per cell.
    pub cell_size: usize,
    pub pyramid_levels: usize,
    /// Which frontend makes and follows the tracks (KLT by default).
    pub frontend: Frontend,
    pub fast: FastParams,
    pub klt: KltParams,
    /// ORB settings, used when `frontend` is [`Frontend::Orb`].
    pub orb: OrbParams,
    /// Sampson threshold of the five-point RANSAC, pixels.
    pub essential_threshold_px: f64,
    /// Reprojection threshold of PnP and triangulation, pixels.
    pub reprojection_threshold_px: f64,
    /// Feature position noise (1σ), pixels: scales the pose covariance.
    pub pixel_sigma_px: f64,
    /// Median parallax needed before initialising, degrees.
    pub init_parallax_deg: f64,
    /// Least parallax for triangulating a point, degrees: at initialisation each point's own,
    /// later the baseline against the map's median depth. A trade-off, measured: at 1° instead
    /// of 0.5° the young map's scale holds better after take-off (a per-point gate keeps the
    /// points whose noise made them look near; `office_tour`'s first leg read 17 % long at
    /// 0.5°, 1–5 % at 1°) and `wall_approach` held at 7 of seeds 106–113 instead of none, but
    /// `office_tour` then strikes at 1 of its 3 CI seeds, and the real KITTI drive's Sim(3) ATE
    /// goes 0.119 → 0.221 m. The scene key `[vo] triangulation_parallax` sets it per scene.
    pub triangulation_parallax_deg: f64,
    /// Rotation-compensated median parallax since the last keyframe that makes a new one.
    pub keyframe_parallax_deg: f64,
    /// Fewer PnP inliers than this and the pose is not claimed.
    pub min_inliers: usize,
    /// The inliers must cover at least this many cells of a 4×4 grid over the image.
    pub min_spread_cells: usize,
    /// 1σ drift growth as a fraction of distance travelled (for the covariance). 1 %: the
    /// tour drifts 0.3–1.7 % with the scale filter, and at 2 % its claimed 3σ grew to 3.3 m
    /// against a true error of 0.12 m, so the flight controller leaned on its own IMU (the
    /// CI seeds' worst waypoint miss 0.47 m at 2 %, 0.26 m at 1 %; every claimed pose of the
    /// suite is still inside 3σ on ≥ 99.7 % of frames).
    pub drift_per_distance: f64,
    /// Rangefinder noise (1σ), metres: how far the height-against-map scale fit is trusted.
    pub range_sigma_m: f64,
    /// Positions are claimed only in metres: no pose is claimed (quality 0) until the scale is
    /// known to `max_scale_rel_sigma`. Implied once a rangefinder reading has arrived.
    pub require_metric_scale: bool,
    /// Relative 1σ of the metres-per-unit scale above which the scale counts as unknown.
    pub max_scale_rel_sigma: f64,
    /// 1σ of the gyro's frame-to-frame rotation, radians: the weight of the gyro prior on the
    /// tracked pose's rotation (used when IMU samples come with the frames).
    pub gyro_prior_sigma_rad: f64,
    /// Keyframes in the local bundle adjustment window; below 3, no bundle adjustment.
    pub local_ba_keyframes: usize,
    /// Length of the accelerometer scale fit's window, s.
    pub imu_scale_window_s: f64,
    pub seed: u64,
}

impl VoConfig {
    /// Defaults tuned for 640×480-class indoor cameras; only the intrinsics are required.
    pub fn new(camera: CameraIntrinsics) -> Self {
        Self {
            camera,
            body_from_camera: Isometry3::identity(),
            rangefinder_dir_body: Vector3::new(0.0, 0.0, -1.0),
            max_features: 200,
            cell_size: 32,
            pyramid_levels: 4,
            frontend: Frontend::Klt,
            fast: FastParams::default(),
            klt: KltParams::default(),
            orb: OrbParams::default(),
            essential_threshold_px: 1.0,
            reprojection_threshold_px: 2.0,
            pixel_sigma_px: 0.7,
            init_parallax_deg: 1.0,
            triangulation_parallax_deg: 0.5,
            keyframe_parallax_deg: 2.0,
            min_inliers: 20,
            min_spread_cells: 4,
            drift_per_distance: 0.01,
            range_sigma_m: 0.02,
            require_metric_scale: false,
            max_scale_rel_sigma: 0.25,
            gyro_prior_sigma_rad: 0.002,
            local_ba_keyframes: 5,
            imu_scale_window_s: 2.0,
            seed: 0,
        }
    }

    pub fn validate(&self) -> Result<(), VoError> {
        self.camera.validate()?;
        let bad = |what: &str| Err(VoError::Config(what.to_string()));
        if self.max_features < 20 {
            return bad("max_features must be at least 20");
        }
        if self.cell_size < 8 {
            return bad("cell_size must be at least 8 px");
        }
        if !(1..=8).contains(&self.pyramid_levels) {
            return bad("pyramid_levels must be 1..=8");
        }
        if self.klt.half_window == 0 || self.klt.half_window > crate::klt::MAX_HALF {
            return bad("klt.half_window must be 1..=10");
        }
        let pos = [
            self.essential_threshold_px,
            self.reprojection_threshold_px,
            self.pixel_sigma_px,
            self.init_parallax_deg,
            self.triangulation_parallax_deg,
            self.keyframe_parallax_deg,
            self.range_sigma_m,
            self.max_scale_rel_sigma,
            self.gyro_prior_sigma_rad,
            self.imu_scale_window_s,
        ];
        if pos.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return bad("thresholds, sigma and parallax angles must be finite and > 0");
        }
        if self.min_inliers < 6 {
            return bad("min_inliers must be at least 6");
        }
        if !(self.rangefinder_dir_body.norm() - 1.0).abs().lt(&1e-3) {
            return bad("rangefinder_dir_body must be a unit vector");
        }
        Ok(())
    }
}

/// A gyro/accelerometer sample in the body frame. The gyro predicts feature motion between
/// frames and checks the map's rotation; the accelerometer gives the map's scale
/// ([`crate::imu_scale`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub t_us: u64,
    /// rad/s.
    pub gyro: [f64; 3],
    /// m/s², specific force.
    pub accel: [f64; 3],
}

/// A rangefinder reading and when it was taken.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RangeReading {
    pub t_us: u64,
    pub metres: f32,
}

/// One camera frame and the other sensors since the previous frame.
#[derive(Clone, Copy, Debug)]
pub struct FrameInput<'a> {
    /// Capture time, microseconds.
    pub t_us: u64,
    pub image: ImageView<'a>,
    /// The downward rangefinder's latest reading. A rangefinder slower than the camera hands
    /// the same reading to several frames; only a reading newer than the previous frame's is
    /// used, paired with the map's height at its own time.
    pub range: Option<RangeReading>,
    /// IMU samples since the previous frame, in time order.
    pub imu: &'a [ImuSample],
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackingState {
    /// Waiting for enough parallax to build the first map (or a new one after a loss).
    Initializing,
    /// Pose from the map.
    Tracking,
    /// The camera only rotates (or no map yet): rotation from the image, position held.
    RotationOnly,
    /// The image does not support any estimate (no texture, dark, frozen).
    Lost,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ScaleStatus {
    /// Positions are in arbitrary map units.
    Unknown,
    /// Positions are in metres; `relative_spread` is the relative 1σ of the scale in use.
    Metric {
        metres_per_unit: f64,
        relative_spread: f64,
    },
}

/// A tracked feature, for visualisation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedPoint {
    pub px: [f32; 2],
    pub id: u64,
    pub age: u32,
    /// Used by the pose (PnP inlier).
    pub inlier: bool,
    /// Has a triangulated map point.
    pub has_depth: bool,
}

/// The per-frame output.
#[derive(Clone, Debug)]
pub struct VoEstimate {
    pub t_us: u64,
    /// Body pose in the VO world frame (world = body at the first frame).
    pub pose: Isometry3<f64>,
    /// Body velocity in the VO world frame (units/s; m/s when the scale is metric).
    pub velocity: Vector3<f64>,
    /// Covariance of (position x y z, rotation x y z as small world-frame angles).
    pub pose_covariance: Matrix6<f64>,
    pub velocity_covariance: Matrix3<f64>,
    /// 0 = do not use; 100 = many well-spread inliers.
    pub quality: u8,
    /// Increments at every re-initialisation after a loss.
    pub reset_counter: u32,
    pub state: TrackingState,
    pub scale: ScaleStatus,
    pub num_tracks: usize,
    pub num_landmarks: usize,
    pub num_inliers: usize,
    pub keyframe: bool,
    pub points: Vec<TrackedPoint>,
}

#[derive(Clone, Debug)]
struct Track {
    id: u64,
    px: [f32; 2],
    flow: [f32; 2],
    /// Undistorted normalised point (z = 1) now.
    x: Vector3<f64>,
    age: u32,
    /// Pose and normalised point when first seen with a known pose: the first triangulation view.
    anchor: Option<(PoseCw, Vector3<f64>)>,
    /// Normalised point at the last keyframe (parallax test).
    kf_x: Option<Vector3<f64>>,
    /// Normalised point at the initialisation reference frame.
    init_x: Option<Vector3<f64>>,
    landmark: Option<Vector3<f64>>,
    inlier: bool,
    /// Appearance at the last match (ORB; zero with KLT, which needs none).
    desc: Descriptor,
}

#[derive(Clone, Debug, Default)]
struct PnpScratch {
    pts: Vec<Vector3<f64>>,
    xs: Vec<Vector3<f64>>,
    idx: Vec<usize>,
}

/// Median flow below which a not-yet-initialised camera counts as still, pixels.
const STILL_MAX_FLOW_PX: f64 = 0.3;
/// Position variance claimed while still before the first map, m² (2 cm).
const STILL_POS_VAR: f64 = 4e-4;
/// Rotation variance claimed while still, rad² (0.5°).
const STILL_ROT_VAR: f64 = 7.6e-5;
/// Quality claimed while still: usable, but below any tracked pose's.
const STILL_QUALITY: u8 = 30;
/// Frames the initialisation reference must have been held before "not moved" is claimed.
const STILL_MIN_REF_FRAMES: u32 = 5;
const LOST_POS_VAR: f64 = 1.0e4;
/// Frames of (map height, rangefinder height) pairs in the scale fit.
const HEIGHT_WINDOW: usize = 30;
/// Least time between keyframes made only because the view holds few corners, µs.
const POOR_VIEW_KEYFRAME_US: u64 = 95_000;
/// Frames after a map is made during which a better scale re-places its whole displacement:
/// as long as the height fit's window still reaches back to the map's reference frame, the fit
/// describes all of that displacement (a take-off climb of a metre, placed with the first
/// rough fit and frozen, kept its few percent of scale error as a standing offset).
const REPLACE_FRAMES: usize = HEIGHT_WINDOW;
const LOST_ROT_VAR: f64 = 1.0;
/// Longest a map is held through a turn without a pose from it, µs.
const HOLD_MAX_US: u64 = 3_000_000;
/// How fast a hovering body may drift while the map is held through a turn, m/s (the claimed
/// position's 1σ grows by this much a second).
const HOLD_DRIFT_M_S: f64 = 0.1;
/// While the map is held, the body's speed from the accelerometer counts only beyond this,
/// m/s: an accelerometer bias of 0.02 m/s² would otherwise walk a hovering body 9 cm over a
/// 3 s hold, where a leg's start (0.5 m/s² and more) passes it in a tenth of a second.
const HOLD_SPEED_DEADBAND_M_S: f64 = 0.05;
/// Time constant of the claimed velocity a hold starts from, s.
const HOLD_VELOCITY_SMOOTHING_S: f64 = 0.3;
/// How fast the body may have moved, unseen, while the VO was lost, m/s: the doubt a
/// re-initialised map inherits grows by this much per second of loss.
const LOST_DRIFT_M_S: f64 = 0.5;
/// Position doubt a turn adds, as a random walk: this fraction of the map's median depth per
/// √radian turned. Fitted to yaw_in_place, where claimed poses were 71 % inside 3σ (NEES 10–14)
/// and are 100 % with this (NEES 1.5–2.3).
const TURN_DOUBT_OF_DEPTH: f64 = 0.03;
/// Rotation between claimed poses below which turning adds no position doubt, rad (hover jitter).
const TURN_JITTER_RAD: f64 = 1e-3;
/// Levenberg–Marquardt iterations of the local bundle adjustment at each keyframe.
const BA_ITERATIONS: usize = 5;
/// 1σ of the gyro's rotation between keyframes in the bundle adjustment: a floor, rad…
const BA_GYRO_SIGMA_RAD: f64 = 5e-4;
/// …plus an unmodelled bias of this much per second (0.1°/s; an uncalibrated MEMS gyro's).
const BA_GYRO_DRIFT_RAD_S: f64 = 1.75e-3;

/// The visual odometry. Feed frames in capture order with [`Vo::process`].
pub struct Vo {
    cfg: VoConfig,
    rng: ChaCha8Rng,
    prev: Pyramid,
    cur: Pyramid,
    has_prev: bool,
    features: Features,
    grid: Grid,
    tracks: Vec<Track>,
    next_id: u64,
    // Scratch buffers, reused every frame.
    pts: Vec<[f32; 2]>,
    guesses: Vec<[f32; 2]>,
    tracked: Vec<Option<[f32; 2]>>,
    tracked_desc: Vec<Descriptor>,
    queries: Vec<TrackQuery>,
    corners: Vec<Corner>,
    corner_desc: Vec<Descriptor>,
    state: TrackingState,
    initialised_once: bool,
    reset_counter: u32,
    /// World → camera of the current frame (map units).
    pose: PoseCw,
    kf_pose: PoseCw,
    init_ref_pose: PoseCw,
    last_t: Option<u64>,
    median_depth: f64,
    frozen_frames: u32,
    /// The floor points' scale samples.
    floor: FloorFit,
    scale_scratch: Vec<[f64; 3]>,
    pnp_scratch: PnpScratch,
    /// The camera centre claimed, metres (world); the body is claimed a lever arm from it.
    out_cam: Vector3<f64>,
    /// The camera centre in the map (units) at the last claimed pose.
    prev_internal_cam: Vector3<f64>,
    /// The body position claimed at the last frame, metres.
    prev_out_pos: Vector3<f64>,
    path_since_init: f64,
    /// What the scale's doubt can have put into the position since the map was made, m: each
    /// step times the scale's relative 1σ at the time, summed (the steps share their error,
    /// so it adds up, and a tour that comes back home has not undone it).
    scale_doubt_m: f64,
    rot_var: f64,
    /// Position variance grown by turning since the map was made, m², and the camera rotation
    /// of the last claimed pose it was measured from.
    turn_var: f64,
    turn_from: Option<Matrix3<f64>>,
    /// Position variance carried into this map from before a loss, m²: the output goes on
    /// from where the last map left it, error included.
    carried_var: f64,
    /// The last claimed position's variance (largest axis), m², and its time, µs.
    last_claim: Option<(f64, u64)>,
    /// Since when the map is held through a turn ([`Vo::hold_through_turn`]), µs.
    held_since_us: Option<u64>,
    /// Cells of the 4×4 grid the last pose's inliers covered.
    spread_cells: usize,
    lm_at_kf: usize,
    /// Tracks right after the last keyframe's detection: what this view can hold.
    tracks_at_kf: usize,
    /// Capture time of the last keyframe.
    kf_t_us: u64,
    /// This frame's rangefinder reading (metres, time) when it is new since the last frame.
    cur_range: Option<(f64, u64)>,
    /// The body's map height and time at the last tracked frame (to place a reading taken
    /// between that frame and this one).
    prev_height: Option<(u64, f64)>,
    range_seen: bool,
    /// Specific force summed in the VO world before the first map: its direction is up.
    accel_sum: Vector3<f64>,
    /// Rangefinder reading at the initialisation reference frame.
    init_ref_range: Option<(f64, u64)>,
    heights: HeightScale,
    /// Accelerometer against the map's motion over a sliding window.
    imu_scale: ImuScale,
    /// Once the map has a scale: the filter that keeps it with the accelerometer.
    scale_filter: ScaleFilter,
    /// Adopted scale (metres per unit) and its relative 1σ when adopted.
    scale_fit: Option<(f64, f64)>,
    /// Keyframes since the scale fit in use, each counted by its parallax against the
    /// keyframe threshold (at most one): a view too poor in corners to hold `max_features`
    /// makes a keyframe at every frame, and each adds little new map.
    keyframes_since_fit: f64,
    /// Output (metres) and internal (units) camera centres at the current map's reference frame.
    out_at_init: Vector3<f64>,
    int_at_init: Vector3<f64>,
    /// The output has been placed in metres in the current map.
    placed_in_map: bool,
    /// Height pairs pushed since the map was made (does the fit window reach back to it?).
    heights_since_init: usize,
    prev_claimed: bool,
    /// This frame's gyro-predicted world → camera rotation.
    rot_prior: Option<RotationPrior>,
    /// The gyro's camera rotation since the initialisation reference and since the last
    /// keyframe; `None` where a frame came without IMU samples.
    gyro_since_ref: GyroSince,
    gyro_since_kf: GyroSince,
    /// The last gyro rate of the previous frame's IMU batch (holds until the next sample).
    held_imu: Option<ImuSample>,
    /// The body's velocity while the map is held (world, m/s), from the last claimed
    /// velocity and the accelerometer since ([`Vo::hold_through_turn`]).
    hold_velocity: Vector3<f64>,
    /// The recent claimed velocity, smoothed over [`HOLD_VELOCITY_SMOOTHING_S`] (world; m/s
    /// once the scale is metric).
    claimed_velocity: Vector3<f64>,
    /// Frames since the initialisation reference was (re)taken.
    frames_since_ref: u32,
    window: KeyframeWindow,
}

impl Vo {
    pub fn new(cfg: VoConfig) -> Result<Self, VoError> {
        cfg.validate()?;
        let grid = Grid::new(cfg.camera.width, cfg.camera.height, cfg.cell_size);
        let pose = camera_pose_from_body(&Isometry3::identity(), &cfg.body_from_camera);
        Ok(Self {
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            prev: Pyramid::new(cfg.pyramid_levels),
            cur: Pyramid::new(cfg.pyramid_levels),
            has_prev: false,
            features: Features::new(cfg.frontend, cfg.orb),
            grid,
            tracks: Vec::with_capacity(cfg.max_features * 2),
            next_id: 0,
            pts: Vec::with_capacity(cfg.max_features * 2),
            guesses: Vec::with_capacity(cfg.max_features * 2),
            tracked: Vec::with_capacity(cfg.max_features * 2),
            tracked_desc: Vec::with_capacity(cfg.max_features * 2),
            queries: Vec::with_capacity(cfg.max_features * 2),
            corners: Vec::with_capacity(cfg.max_features * 2),
            corner_desc: Vec::with_capacity(cfg.max_features * 2),
            state: TrackingState::Initializing,
            initialised_once: false,
            reset_counter: 0,
            pose,
            kf_pose: pose,
            init_ref_pose: pose,
            last_t: None,
            median_depth: 1.0,
            frozen_frames: 0,
            floor: FloorFit::new(31),
            scale_scratch: Vec::new(),
            pnp_scratch: PnpScratch::default(),
            out_cam: cfg.body_from_camera.translation.vector,
            prev_internal_cam: Vector3::zeros(),
            prev_out_pos: Vector3::zeros(),
            path_since_init: 0.0,
            scale_doubt_m: 0.0,
            rot_var: 0.0,
            turn_var: 0.0,
            turn_from: None,
            carried_var: 0.0,
            last_claim: None,
            held_since_us: None,
            spread_cells: 16,
            lm_at_kf: 0,
            tracks_at_kf: 0,
            kf_t_us: 0,
            cur_range: None,
            prev_height: None,
            range_seen: false,
            accel_sum: Vector3::zeros(),
            init_ref_range: None,
            heights: HeightScale::new(HEIGHT_WINDOW),
            imu_scale: ImuScale::new(cfg.imu_scale_window_s),
            scale_filter: ScaleFilter::default(),
            scale_fit: None,
            keyframes_since_fit: 0.0,
            out_at_init: Vector3::zeros(),
            int_at_init: Vector3::zeros(),
            placed_in_map: false,
            heights_since_init: 0,
            prev_claimed: false,
            rot_prior: None,
            gyro_since_ref: GyroSince::default(),
            gyro_since_kf: GyroSince::default(),
            held_imu: None,
            hold_velocity: Vector3::zeros(),
            claimed_velocity: Vector3::zeros(),
            frames_since_ref: STILL_MIN_REF_FRAMES,
            window: KeyframeWindow::new(cfg.local_ba_keyframes),
            cfg,
        })
    }

    pub fn config(&self) -> &VoConfig {
        &self.cfg
    }

    /// Use another calibration from the next frame on, keeping the map and pose (a companion
    /// computer that loads a new calibration file; the bench uses it to inject a wrong one).
    /// The image size cannot change: the pyramid and grid are sized once.
    pub fn set_camera(&mut self, camera: CameraIntrinsics) -> Result<(), VoError> {
        camera.validate()?;
        let (w, h) = (self.cfg.camera.width, self.cfg.camera.height);
        if (camera.width, camera.height) != (w, h) {
            return Err(VoError::FrameSizeChanged {
                got_w: camera.width,
                got_h: camera.height,
                want_w: w,
                want_h: h,
            });
        }
        self.cfg.camera = camera;
        Ok(())
    }

    /// Processes one frame and returns the estimate at its capture time.
    pub fn process(&mut self, f: &FrameInput) -> Result<VoEstimate, VoError> {
        let (w, h) = (self.cfg.camera.width, self.cfg.camera.height);
        if f.image.width != w || f.image.height != h {
            return Err(VoError::FrameSizeChanged {
                got_w: f.image.width,
                got_h: f.image.height,
                want_w: w,
                want_h: h,
            });
        }
        ImageView::new(f.image.data, f.image.width, f.image.height, f.image.stride)?;
        if let Some(prev) = self.last_t
            && f.t_us <= prev
        {
            return Err(VoError::TimeNotIncreasing {
                t_us: f.t_us,
                prev_us: prev,
            });
        }
        let prev_t = self.last_t;
        let dt = prev_t.map(|p| (f.t_us - p) as f64 * 1e-6);
        self.last_t = Some(f.t_us);
        let range = f
            .range
            .filter(|r| r.metres.is_finite() && r.metres > 0.05 && r.t_us <= f.t_us);
        self.range_seen |= range.is_some();
        let fresh = range.filter(|r| prev_t.is_none_or(|p| r.t_us > p));
        self.cur_range = fresh.map(|r| (f64::from(r.metres), r.t_us));
        if !self.initialised_once {
            let r_wb = self.body_rotation(&self.pose);
            for s in f.imu {
                let a = Vector3::from(s.accel);
                if a.iter().all(|v| v.is_finite()) {
                    self.accel_sum += r_wb * a;
                }
            }
        }

        self.cur.build(&f.image);
        self.frames_since_ref = self.frames_since_ref.saturating_add(1);
        self.features.begin_frame(&self.cur);
        let held_before = self.held_imu;
        if let Some(s) = f.imu.last() {
            self.held_imu = Some(*s);
        }
        if self.has_prev {
            self.frozen_frames = if frame_identical(&self.prev, &self.cur) {
                self.frozen_frames + 1
            } else {
                0
            };
            let r_pred = prev_t.and_then(|p| {
                predict_camera_rotation(f.imu, (p, f.t_us), held_before, &self.cfg.body_from_camera)
            });
            let dt_s = dt.unwrap_or(0.0);
            self.gyro_since_ref.advance(r_pred.as_ref(), dt_s);
            self.gyro_since_kf.advance(r_pred.as_ref(), dt_s);
            self.track_features(r_pred.as_ref());
            // World → camera now = (cam_cur ← cam_prev) · (world → cam_prev), when the
            // previous rotation came from the map (a rotation-only fit of a moving camera
            // before the first map takes parallax for rotation).
            self.rot_prior = r_pred
                .filter(|_| self.state == TrackingState::Tracking)
                .map(|r| RotationPrior {
                    r: r.into_inner() * self.pose.r,
                    sigma_rad: self.cfg.gyro_prior_sigma_rad,
                });
        } else {
            self.rot_prior = None;
        }

        let mut info: Option<Matrix6<f64>> = None;
        let mut keyframe = false;
        // The rotation-compensated parallax of a keyframe made from the tracked map.
        let mut kf_parallax = None;
        match self.state {
            TrackingState::Tracking => match self.track_pose() {
                // A map that turns the camera where the gyro says it did not is a wrong map
                // (a mirrored or collapsed initialisation, features on a moving thing): drop
                // it rather than claim a pose from it.
                Some(_) if !self.gyro_agrees_since_keyframe() => self.lose(),
                Some(h) => {
                    info = Some(h);
                    self.held_since_us = None;
                    kf_parallax = self.maybe_keyframe();
                    keyframe = kf_parallax.is_some();
                    if let Some((r, _)) = self.cur_range {
                        self.scale_from_range(r);
                    }
                }
                None => match self.hold_through_turn(f.t_us, prev_t, f.imu, held_before) {
                    Some((h, keyframe_now)) => {
                        info = Some(h);
                        keyframe = keyframe_now;
                    }
                    None => self.lose(),
                },
            },
            _ => {
                if self.try_initialise() {
                    keyframe = true;
                    self.state = TrackingState::Tracking;
                    info = self.track_pose();
                    if info.is_none() {
                        self.lose();
                    }
                }
            }
        }
        if self.frozen_frames >= 2 && self.state == TrackingState::Tracking {
            // Identical frames while the map is fine: the camera (or its driver) froze. Keep
            // the map but stop claiming a pose until the picture moves again.
            info = None;
        }
        let body = info.is_some().then(|| self.body_parts(&self.pose));
        let up = self.up_world();
        let pose = body.map(|b| (b.r_wb, b.cam, b.lever));
        self.imu_scale
            .observe(f.t_us, f.imu, held_before, pose, &up);
        self.scale_filter.observe(&FrameMotion {
            t_us: f.t_us,
            imu: f.imu,
            held: held_before,
            pose,
            measured: self.held_since_us.is_none(),
            up,
            depth: self.median_depth,
            // A keyframe made while the map is held counts whole.
            keyframe: kf_parallax.map_or(f64::from(u8::from(keyframe)), |p| self.keyframe_share(p)),
        });
        if let Some(body) = body {
            self.update_scale(kf_parallax, body, &up);
        }
        let still = info.is_none() && self.stationary_before_init();
        std::mem::swap(&mut self.prev, &mut self.cur);
        self.has_prev = true;
        let mut est = self.make_estimate(f.t_us, dt, info, keyframe);
        if still {
            // Before the first map, a camera whose features have not moved has not moved:
            // claim the start pose, with a modest quality and a covariance for the slack that
            // sub-pixel flow allows, so a drone waiting on the ground has external nav.
            est.pose_covariance = Matrix6::from_diagonal(&nalgebra::Vector6::new(
                STILL_POS_VAR,
                STILL_POS_VAR,
                STILL_POS_VAR,
                STILL_ROT_VAR,
                STILL_ROT_VAR,
                STILL_ROT_VAR,
            ));
            est.velocity_covariance = Matrix3::identity() * STILL_POS_VAR;
            est.quality = STILL_QUALITY;
        }
        Ok(est)
    }

    /// Never initialised, the picture live, and the tracks since the reference frame still
    /// within a fraction of a pixel of where they were (median over at least twice the
    /// inlier minimum, spread over the image).
    fn stationary_before_init(&self) -> bool {
        // Features born a frame ago have not had time to move, whatever the camera does: the
        // reference must be old enough for stillness to mean something.
        if self.initialised_once
            || self.frozen_frames > 0
            || !self.has_prev
            || self.frames_since_ref < STILL_MIN_REF_FRAMES
        {
            return false;
        }
        let mut angles: Vec<f64> = self
            .tracks
            .iter()
            .filter_map(|t| {
                t.init_x
                    .map(|r| r.normalize().dot(&t.x.normalize()).clamp(-1.0, 1.0).acos())
            })
            .collect();
        if angles.len() < 2 * self.cfg.min_inliers {
            return false;
        }
        let mut cells = [false; 16];
        for t in self.tracks.iter().filter(|t| t.init_x.is_some()) {
            let cx = (t.px[0] as usize * 4 / self.cfg.camera.width.max(1)).min(3);
            let cy = (t.px[1] as usize * 4 / self.cfg.camera.height.max(1)).min(3);
            cells[cy * 4 + cx] = true;
        }
        if cells.iter().filter(|c| **c).count() < self.cfg.min_spread_cells {
            return false;
        }
        let mid = angles.len() / 2;
        angles.select_nth_unstable_by(mid, f64::total_cmp);
        angles[mid] < STILL_MAX_FLOW_PX / self.cfg.camera.fx
    }

    /// Camera rotation prev → cur predicted by integrating the gyro (body frame).
    fn track_features(&mut self, r_pred: Option<&Rotation3<f64>>) {
        self.pts.clear();
        self.guesses.clear();
        self.queries.clear();
        let cam = self.cfg.camera;
        for t in &self.tracks {
            self.pts.push(t.px);
            let g = match r_pred {
                Some(r) => {
                    let b = r * t.x;
                    cam.project(&b)
                        .map(|p| [p.x as f32, p.y as f32])
                        .unwrap_or(t.px)
                }
                None => [t.px[0] + t.flow[0], t.px[1] + t.flow[1]],
            };
            self.guesses.push(g);
            self.queries.push(TrackQuery {
                guess: g,
                desc: t.desc,
                fresh: t.age == 0,
            });
        }
        self.features.track(
            &self.prev,
            &self.cur,
            &self.pts,
            &self.guesses,
            &self.queries,
            &self.cfg.klt,
            &mut self.tracked,
            &mut self.tracked_desc,
        );
        let mut i = 0;
        let tracked = &self.tracked;
        self.tracks.retain(|_| {
            let keep = tracked[i].is_some();
            i += 1;
            keep
        });
        let found = self
            .tracked
            .iter()
            .zip(&self.tracked_desc)
            .filter_map(|(r, d)| r.map(|r| (r, d)));
        for (k, (r, d)) in found.enumerate() {
            let t = &mut self.tracks[k];
            t.flow = [r[0] - t.px[0], r[1] - t.px[1]];
            t.px = r;
            t.desc = *d;
            let n = cam.unproject(r[0] as f64, r[1] as f64);
            t.x = Vector3::new(n.x, n.y, 1.0);
            t.age += 1;
        }
    }

    /// Fills free grid cells with new corners, anchored at the current pose when it is known.
    fn detect(&mut self, anchored: bool) {
        if self.tracks.len() >= self.cfg.max_features {
            return;
        }
        self.grid.clear();
        for t in &self.tracks {
            self.grid.mark(t.px[0], t.px[1]);
        }
        self.corners.clear();
        let border = self.cfg.fast.border.max(self.cfg.klt.half_window + 3);
        let fp = FastParams {
            border,
            ..self.cfg.fast
        };
        self.features.detect(
            &self.cur,
            &mut self.grid,
            &fp,
            self.cfg.max_features - self.tracks.len(),
            &mut self.corners,
            &mut self.corner_desc,
        );
        let cam = self.cfg.camera;
        for (c, d) in self.corners.iter().zip(&self.corner_desc) {
            let n = cam.unproject(c.x as f64, c.y as f64);
            let x = Vector3::new(n.x, n.y, 1.0);
            self.tracks.push(Track {
                id: self.next_id,
                px: [c.x, c.y],
                flow: [0.0, 0.0],
                x,
                age: 0,
                anchor: anchored.then_some((self.pose, x)),
                kf_x: Some(x),
                init_x: None,
                landmark: None,
                inlier: false,
                desc: *d,
            });
            self.next_id += 1;
        }
    }

    fn deg(&self, d: f64) -> f64 {
        d.to_radians()
    }

    fn reset_init_reference(&mut self) {
        self.detect(false);
        for t in &mut self.tracks {
            t.init_x = Some(t.x);
            t.landmark = None;
            t.anchor = None;
        }
        self.init_ref_pose = self.pose;
        self.init_ref_range = self.cur_range;
        // The first frame's reference is as old as the picture: nothing has moved yet.
        if self.has_prev {
            self.frames_since_ref = 0;
        }
        self.gyro_since_ref.restart();
    }

    /// Whether the map's rotation since the last keyframe, and since the map's reference
    /// frame, matches the gyro's (true without IMU): the first catches a sudden wrong turn,
    /// the second a slow one.
    fn gyro_agrees_since_keyframe(&self) -> bool {
        let rel =
            |from: &PoseCw| Rotation3::from_matrix_unchecked(self.pose.r * from.r.transpose());
        self.gyro_since_kf.agrees(&rel(&self.kf_pose))
            && self.gyro_since_ref.agrees(&rel(&self.init_ref_pose))
    }

    /// Initialisation / re-initialisation by five-point RANSAC against a reference frame.
    fn try_initialise(&mut self) -> bool {
        let n_ref = self.tracks.iter().filter(|t| t.init_x.is_some()).count();
        if n_ref < 2 * self.cfg.min_inliers {
            self.reset_init_reference();
            self.state = if self.initialised_once {
                TrackingState::Lost
            } else {
                TrackingState::Initializing
            };
            return false;
        }
        let (mut x1, mut x2, mut idx) = (Vec::new(), Vec::new(), Vec::new());
        for (i, t) in self.tracks.iter().enumerate() {
            if let Some(r) = t.init_x {
                x1.push(r);
                x2.push(t.x);
                idx.push(i);
            }
        }
        let mut angles: Vec<f64> = x1
            .iter()
            .zip(&x2)
            .map(|(a, b)| a.normalize().dot(&b.normalize()).clamp(-1.0, 1.0).acos())
            .collect();
        let raw_parallax = median(&mut angles);
        let f1: Vec<Vector3<f64>> = x1.iter().map(|v| v.normalize()).collect();
        let f2: Vec<Vector3<f64>> = x2.iter().map(|v| v.normalize()).collect();
        let ang_th = self.cfg.essential_threshold_px / self.cfg.camera.focal();
        // Rotation only: the gyro's where there is one (a vision fit takes the parallax of a
        // slow translation for rotation); a rotation fit that fails means no usable features.
        let gyro = self.gyro_since_ref.r;
        let rot = match (
            rotation_ransac(&f1, &f2, 2.0 * ang_th, 0.999, 200, &mut self.rng),
            gyro,
        ) {
            (Some(_), Some(g)) => Some(g),
            (r, _) => r.map(|r| r.0),
        };
        if raw_parallax < self.deg(self.cfg.init_parallax_deg) {
            self.rotate_only(rot);
            return false;
        }
        // The five-point essential matrix, checked against the gyro: where their rotations
        // part (a small climb of a forward camera looks like a pitch to the five-point
        // solver), the gyro's rotation is taken and only the translation solved for. Where
        // they agree, the image's rotation is the finer one (no bias, no time offset).
        let five = essential_ransac(&x1, &x2, ang_th, 0.999, 300, &mut self.rng);
        let departs = |rp: &RelativePose| {
            let vision = Rotation3::from_matrix_unchecked(rp.rotation);
            self.gyro_since_ref
                .departure(&vision)
                .is_some_and(|d| d > INIT_GYRO_AGREE_RAD)
        };
        let solved = match gyro {
            Some(g) if five.as_ref().is_none_or(departs) => {
                translation_ransac(&x1, &x2, g.matrix(), ang_th, 0.999, 100, &mut self.rng)
            }
            _ => five,
        };
        let Some(rp) = solved else {
            self.rotate_only(rot);
            return false;
        };
        // Parallax left after removing the rotation: pure rotation has none.
        let r = rp.rotation;
        let mut comp: Vec<f64> = (0..x1.len())
            .filter(|&i| rp.inliers[i])
            .map(|i| (r * f1[i]).dot(&f2[i]).clamp(-1.0, 1.0).acos())
            .collect();
        let comp_parallax = median(&mut comp);
        if rp.num_inliers * 2 < 3 * self.cfg.min_inliers
            || comp_parallax < self.deg(self.cfg.init_parallax_deg)
        {
            self.rotate_only(rot);
            return false;
        }
        // Triangulate in the reference camera frame, baseline 1.
        let t = rp.translation;
        let th2 = (self.cfg.reprojection_threshold_px / self.cfg.camera.focal()).powi(2);
        let min_par = self.deg(self.cfg.triangulation_parallax_deg);
        let c2 = -r.transpose() * t;
        let mut pts: Vec<(usize, Vector3<f64>)> = Vec::new();
        for k in 0..x1.len() {
            if !rp.inliers[k] {
                continue;
            }
            let Some(p) = triangulate(
                &Matrix3::identity(),
                &Vector3::zeros(),
                &r,
                &t,
                &x1[k],
                &x2[k],
            ) else {
                continue;
            };
            let ok = p.z > 0.0
                && (r * p + t).z > 0.0
                && parallax(&Vector3::zeros(), &c2, &p) >= min_par
                && reprojection_error2(&Matrix3::identity(), &Vector3::zeros(), &p, &x1[k])
                    .is_some_and(|e| e < th2)
                && reprojection_error2(&r, &t, &p, &x2[k]).is_some_and(|e| e < th2);
            if ok {
                pts.push((idx[k], p));
            }
        }
        if pts.len() * 2 < 3 * self.cfg.min_inliers {
            self.rotate_only(rot);
            return false;
        }
        // Map scale: the first map has median depth 1 unit... unless we have been here before,
        // in which case keep the previous map's median depth so units stay roughly comparable.
        let mut depths: Vec<f64> = pts.iter().map(|(_, p)| p.z).collect();
        let md = median(&mut depths);
        let s = if self.initialised_once {
            self.median_depth / md
        } else {
            1.0 / md
        };
        let reference = self.init_ref_pose;
        let rw = reference.r.transpose();
        self.window.clear();
        if self.cfg.local_ba_keyframes >= 3 {
            self.window.push(
                reference,
                self.tracks
                    .iter()
                    .filter_map(|t| t.init_x.map(|x| (t.id, x.xy()))),
                None,
            );
        }
        for t in &mut self.tracks {
            t.landmark = None;
            t.anchor = t.init_x.map(|x| (reference, x));
            t.init_x = None;
        }
        for (i, p) in &pts {
            self.tracks[*i].landmark = Some(rw * (s * p - reference.t));
        }
        // Current pose: x_cur = R x_ref + s t, x_ref = R_ref x_w + t_ref.
        self.pose = PoseCw {
            r: r * reference.r,
            t: r * reference.t + s * t,
        };
        if self.initialised_once {
            self.reset_counter += 1;
        }
        self.initialised_once = true;
        self.floor.clear();
        self.path_since_init = 0.0;
        self.scale_doubt_m = 0.0;
        self.turn_var = 0.0;
        // After a loss the output goes on from the old map's last claim: its doubt, and what the
        // body can have moved unseen since, stay with it.
        self.carried_var = self.last_claim.map_or(0.0, |(var, at)| {
            let unseen =
                LOST_DRIFT_M_S * self.last_t.unwrap_or(at).saturating_sub(at) as f64 * 1e-6;
            var + unseen * unseen
        });
        self.turn_from = None;
        // A new map has new units: fit its scale afresh, starting from the reference frame.
        self.heights.clear();
        self.imu_scale.clear();
        self.scale_filter.clear();
        self.scale_fit = None;
        self.keyframes_since_fit = 0.0;
        self.out_at_init = self.out_cam;
        self.int_at_init = self.body_parts(&reference).cam;
        self.prev_internal_cam = self.int_at_init;
        self.placed_in_map = false;
        self.heights_since_init = 0;
        self.prev_height = None;
        if let Some((r, at)) = self.init_ref_range {
            let up = self.up_world();
            self.push_height(self.body_parts(&reference), &up, r, at, at);
        }
        self.new_keyframe(self.gyro_since_ref);
        true
    }

    fn rotate_only(&mut self, r: Option<Rotation3<f64>>) {
        match r {
            Some(r) => {
                // f_cur = R f_ref: the camera rotated by R relative to the reference, in place.
                let c = self.init_ref_pose.center();
                let rc = r.into_inner() * self.init_ref_pose.r;
                self.pose = PoseCw { r: rc, t: -rc * c };
                self.state = TrackingState::RotationOnly;
            }
            None => self.state = TrackingState::Lost,
        }
    }

    /// Turning on the spot, the map's points leave the view and none can be made without a
    /// baseline; rather than drop a map whose scale is known (a new one's is not, and the
    /// flight controller fails safe), hold it: the body stays where it was, the camera turns
    /// by the gyro — and moves on its mount's lever, the baseline from which the points coming
    /// into view are triangulated in the same map and scale. Keyframes keep coming at the
    /// poor-view rate. Held for at most [`HOLD_MAX_US`], while the image still tracks (a
    /// blank, dark or frozen picture is a loss), with the claimed position's doubt growing at
    /// [`HOLD_DRIFT_M_S`]. Returns the held pose's information and whether a keyframe was made.
    fn hold_through_turn(
        &mut self,
        t_us: u64,
        prev_t: Option<u64>,
        imu: &[ImuSample],
        held: Option<ImuSample>,
    ) -> Option<(Matrix6<f64>, bool)> {
        let r_cw = self.rot_prior?.r;
        let (s, _) = self.scale_in_use()?;
        if self.held_since_us.is_none() {
            self.hold_velocity = self.claimed_velocity;
        }
        let since = *self.held_since_us.get_or_insert(t_us);
        let held_s = t_us.saturating_sub(since) as f64 * 1e-6;
        if self.tracks.len() < 2 * self.cfg.min_inliers
            || self.frozen_frames > 0
            || t_us.saturating_sub(since) > HOLD_MAX_US
        {
            return None;
        }
        // Body (map units) = camera centre + lever (metres) / scale, before and after; the body
        // moves as the accelerometer says (a turn often runs into the next leg's start, and a
        // body held still there gives the new points the mount's few centimetres of swing as
        // their baseline instead of the leg's: office_tour's last leg read 2.7–5× short).
        let t_cb = self.cfg.body_from_camera.inverse().translation.vector;
        let r_wc_old = self.pose.r.transpose();
        let moved = self.hold_displacement(prev_t, t_us, imu, held);
        let body = self.pose.center() + r_wc_old * t_cb / s + moved / s;
        let c_new = body - r_cw.transpose() * t_cb / s;
        self.pose = PoseCw {
            r: r_cw,
            t: -(r_cw * c_new),
        };
        for t in &mut self.tracks {
            t.inlier = false;
        }
        let sigma_t = (HOLD_DRIFT_M_S * held_s).max(0.01) / s;
        let sigma_r = self.cfg.gyro_prior_sigma_rad;
        let cov = Matrix6::from_diagonal(&nalgebra::Vector6::new(
            sigma_r * sigma_r,
            sigma_r * sigma_r,
            sigma_r * sigma_r,
            sigma_t * sigma_t,
            sigma_t * sigma_t,
            sigma_t * sigma_t,
        ));
        let since_kf = self.last_t.unwrap_or(0).saturating_sub(self.kf_t_us);
        let keyframe = since_kf >= POOR_VIEW_KEYFRAME_US;
        if keyframe {
            self.new_keyframe(self.gyro_since_kf);
        }
        Some((cov.try_inverse()?, keyframe))
    }

    /// The body's displacement (world, metres) over (`prev_t`, `t_us`] while the map is held:
    /// the held velocity, carried on by the accelerometer (gravity removed along the map's up),
    /// counted beyond [`HOLD_SPEED_DEADBAND_M_S`].
    fn hold_displacement(
        &mut self,
        prev_t: Option<u64>,
        t_us: u64,
        imu: &[ImuSample],
        held: Option<ImuSample>,
    ) -> Vector3<f64> {
        let Some(from) = prev_t else {
            return Vector3::zeros();
        };
        let r_wb = self.body_rotation(&self.pose);
        let gravity = crate::imu_scale::G * self.up_world();
        let mut v = self.hold_velocity;
        let mut p = Vector3::zeros();
        for_each_held(imu, held, (from, t_us), |cur, h| {
            let a = Vector3::from(cur.accel);
            if h <= 0.0 || !a.iter().all(|x| x.is_finite()) {
                return;
            }
            v += (r_wb * a - gravity) * h;
            let speed = v.norm();
            if speed > HOLD_SPEED_DEADBAND_M_S {
                p += v * ((speed - HOLD_SPEED_DEADBAND_M_S) / speed * h);
            }
        });
        self.hold_velocity = v;
        p
    }

    fn lose(&mut self) {
        self.held_since_us = None;
        self.state = TrackingState::Lost;
        self.window.clear();
        for t in &mut self.tracks {
            t.landmark = None;
            t.anchor = None;
            t.inlier = false;
        }
        self.reset_init_reference();
    }

    /// PnP against the landmarks; returns the pose information matrix when the pose holds.
    fn track_pose(&mut self) -> Option<Matrix6<f64>> {
        // Reuse the match buffers across frames.
        let mut scratch = std::mem::take(&mut self.pnp_scratch);
        let r = self.track_pose_with(&mut scratch);
        self.pnp_scratch = scratch;
        r
    }

    fn track_pose_with(&mut self, scratch: &mut PnpScratch) -> Option<Matrix6<f64>> {
        let PnpScratch { pts, xs, idx } = scratch;
        pts.clear();
        xs.clear();
        idx.clear();
        for (i, t) in self.tracks.iter().enumerate() {
            if let Some(p) = t.landmark {
                pts.push(p);
                xs.push(t.x);
                idx.push(i);
            }
        }
        for t in &mut self.tracks {
            t.inlier = false;
        }
        if pts.len() < self.cfg.min_inliers {
            return None;
        }
        let f = self.cfg.camera.focal();
        let res = pnp_ransac_with_prior(
            pts,
            xs,
            self.cfg.reprojection_threshold_px / f,
            self.cfg.pixel_sigma_px / f,
            0.999,
            200,
            self.rot_prior.as_ref(),
            &mut self.rng,
        )?;
        if res.num_inliers < self.cfg.min_inliers {
            return None;
        }
        // Spread: inliers must cover enough of a 4×4 grid, or the pose is poorly constrained.
        let mut cells = [false; 16];
        let (w, h) = (self.cfg.camera.width as f32, self.cfg.camera.height as f32);
        for (k, &i) in idx.iter().enumerate() {
            let t = &mut self.tracks[i];
            if res.inliers[k] {
                t.inlier = true;
                let cx = ((t.px[0] / w * 4.0) as usize).min(3);
                let cy = ((t.px[1] / h * 4.0) as usize).min(3);
                cells[cy * 4 + cx] = true;
            } else {
                t.landmark = None; // an outlier: drop its point, it may be re-triangulated
            }
        }
        self.spread_cells = cells.iter().filter(|c| **c).count();
        if self.spread_cells < self.cfg.min_spread_cells {
            return None;
        }
        self.pose = res.pose;
        Some(res.information)
    }

    /// Keyframe policy: enough rotation-compensated parallax since the last keyframe, or the
    /// map thinning out. At a keyframe: triangulate new points, then detect new features.
    /// Returns the keyframe's parallax (radians) when one was made.
    fn maybe_keyframe(&mut self) -> Option<f64> {
        let r_rel = self.pose.r * self.kf_pose.r.transpose();
        let mut par: Vec<f64> = self
            .tracks
            .iter()
            .filter_map(|t| {
                t.kf_x.map(|k| {
                    (r_rel * k.normalize())
                        .dot(&t.x.normalize())
                        .clamp(-1.0, 1.0)
                        .acos()
                })
            })
            .collect();
        let p = if par.is_empty() {
            0.0
        } else {
            median(&mut par)
        };
        let n_lm = self.tracks.iter().filter(|t| t.landmark.is_some()).count();
        let tri_half = 0.5 * self.deg(self.cfg.triangulation_parallax_deg);
        // Thinned since the keyframe (landmarks or tracks lost): replenish at little parallax.
        let thinned =
            n_lm * 3 < self.lm_at_kf * 2 || self.tracks.len() * 10 < self.tracks_at_kf * 7;
        // A view poorer in corners than `max_features` is thin for good. It replenishes at
        // most ten times a second: at 30 frames per second a keyframe at every frame (each a
        // bundle adjustment, with new points on baselines of millimetres) bent the map near a
        // wall; a 10 Hz sequence (KITTI) still gets one per frame.
        let poor = self.tracks.len() * 10 < self.cfg.max_features * 7;
        let since_kf_us = self.last_t.unwrap_or(0).saturating_sub(self.kf_t_us);
        let want = p > self.deg(self.cfg.keyframe_parallax_deg)
            || (thinned && p > tri_half)
            || (poor && p > tri_half && since_kf_us >= POOR_VIEW_KEYFRAME_US)
            // The map's points bunch up on one side (a turn sweeps them out of view): detect
            // and anchor on the other before the pose loses its spread.
            || (self.spread_cells <= self.cfg.min_spread_cells + 2
                && since_kf_us >= POOR_VIEW_KEYFRAME_US)
            || n_lm < 2 * self.cfg.min_inliers;
        if !want {
            return None;
        }
        self.new_keyframe(self.gyro_since_kf);
        Some(p)
    }

    /// The gyro's rotation since the previous keyframe as a bundle-adjustment link: its weight
    /// against a reprojection residual, from the gyro's doubt over that time.
    fn gyro_link(&self, since: GyroSince) -> Option<(Rotation3<f64>, f64)> {
        let r = since.r?;
        let sigma = BA_GYRO_SIGMA_RAD + BA_GYRO_DRIFT_RAD_S * since.elapsed_s;
        let px = self.cfg.pixel_sigma_px / self.cfg.camera.focal();
        Some((r, (px / sigma).powi(2)))
    }

    /// A new keyframe at the current pose; `gyro`: the gyro's rotation since the previous one.
    fn new_keyframe(&mut self, gyro: GyroSince) {
        let th2 = (self.cfg.reprojection_threshold_px / self.cfg.camera.focal()).powi(2);
        let min_par = self.deg(self.cfg.triangulation_parallax_deg);
        let cur = self.pose;
        let c_cur = cur.center();
        let min_baseline = self.median_depth * min_par.tan();
        for t in &mut self.tracks {
            if t.landmark.is_some() {
                continue;
            }
            let Some((a, xa)) = t.anchor else {
                t.anchor = Some((cur, t.x));
                continue;
            };
            // Gate on the baseline the views span against the map's depth, not on each point's
            // measured parallax: keeping only points whose noise made them look near enough
            // would bias the map near and shrink its scale at every rotation-heavy stretch.
            if (c_cur - a.center()).norm() < min_baseline {
                continue;
            }
            let Some(p) = triangulate(&a.r, &a.t, &cur.r, &cur.t, &xa, &t.x) else {
                continue;
            };
            let ok = a.apply(&p).z > 0.0
                && cur.apply(&p).z > 0.0
                && reprojection_error2(&a.r, &a.t, &p, &xa).is_some_and(|e| e < th2)
                && reprojection_error2(&cur.r, &cur.t, &p, &t.x).is_some_and(|e| e < th2);
            if ok {
                t.landmark = Some(p);
            }
        }
        let mut depths: Vec<f64> = self
            .tracks
            .iter()
            .filter_map(|t| t.landmark.map(|p| cur.apply(&p).z))
            .collect();
        if !depths.is_empty() {
            self.median_depth = median(&mut depths);
        }
        let first_new = self.next_id;
        if self.cfg.local_ba_keyframes >= 3 {
            let gyro = self.gyro_link(gyro);
            self.window
                .push(cur, self.tracks.iter().map(|t| (t.id, t.x.xy())), gyro);
            self.adjust_window();
        }
        self.detect(true);
        if self.cfg.local_ba_keyframes >= 3 {
            self.window.extend_newest(
                self.tracks
                    .iter()
                    .filter(|t| t.id >= first_new)
                    .map(|t| (t.id, t.x.xy())),
            );
        }
        for t in &mut self.tracks {
            t.kf_x = Some(t.x);
        }
        self.kf_pose = self.pose;
        self.gyro_since_kf.restart();
        self.lm_at_kf = self.tracks.iter().filter(|t| t.landmark.is_some()).count();
        self.tracks_at_kf = self.tracks.len();
        self.kf_t_us = self.last_t.unwrap_or(0);
    }

    /// Local bundle adjustment over the keyframe window: refines the landmarks and this
    /// keyframe's pose; a landmark that still misses this frame by more than the reprojection
    /// threshold afterwards is dropped (it may be re-triangulated).
    fn adjust_window(&mut self) {
        let mut lms: Vec<(u64, Vector3<f64>)> = self
            .tracks
            .iter()
            .filter_map(|t| t.landmark.map(|p| (t.id, p)))
            .collect();
        let f = self.cfg.camera.focal();
        let params = BundleParams {
            huber: self.cfg.reprojection_threshold_px / f,
            max_iterations: BA_ITERATIONS,
            fixed: 2,
        };
        let Some((pose, _)) = self.window.adjust(&mut lms, &params) else {
            return;
        };
        self.pose = pose;
        let th2 = (self.cfg.reprojection_threshold_px / f).powi(2);
        let tracks = self.tracks.iter_mut().filter(|t| t.landmark.is_some());
        for (t, &(_, p)) in tracks.zip(&lms) {
            t.landmark = reprojection_error2(&pose.r, &pose.t, &p, &t.x)
                .is_some_and(|e| e < th2)
                .then_some(p);
        }
    }

    fn scale_from_range(&mut self, range: f64) {
        if !(range.is_finite() && range > 0.05) {
            return;
        }
        // The floor is level in the world, not against a tilted drone's beam: heights are
        // taken along the map's down (in this camera's frame) and the range projected on it.
        let up = self.up_world();
        let body = self.body_parts(&self.pose);
        let cos = -(body.r_wb * self.cfg.rangefinder_dir_body).dot(&up);
        if cos < 0.7 {
            return;
        }
        let ray = self.pose.r * -up;
        // The camera's height above the floor: the body's (the rangefinder sits at the body's
        // centre) less the camera's height above the body.
        let range = range * cos + body.lever.dot(&up);
        let pts: Vec<Vector3<f64>> = self
            .tracks
            .iter()
            .filter_map(|t| t.landmark.map(|p| self.pose.apply(&p)))
            .collect();
        if let Some(s) = scale_sample(range, &ray, &pts, 12, &mut self.scale_scratch) {
            self.floor.push(s);
        }
    }

    /// Rotation world ← body of a camera pose.
    fn body_rotation(&self, p: &PoseCw) -> Matrix3<f64> {
        self.body_parts(p).r_wb
    }

    /// A camera pose as the body's rotation, the camera centre in the map (units) and the
    /// body's offset from the camera (metres, world). The mount's offset is in metres whatever
    /// the map's unit, so it is added after the scale: applied inside the map, a 8 cm mount in a
    /// map of 3.6 m per unit swung the body 0.3 m off through every 90° turn.
    fn body_parts(&self, p: &PoseCw) -> BodyParts {
        let t_wc = pose_to_isometry(p);
        let t_cb = self.cfg.body_from_camera.inverse();
        BodyParts {
            r_wb: (t_wc.rotation * t_cb.rotation)
                .to_rotation_matrix()
                .into_inner(),
            cam: t_wc.translation.vector,
            lever: t_wc.rotation * t_cb.translation.vector,
        }
    }

    /// Up in the VO world: against the mean specific force before the first map (the drone is
    /// then on the ground or gently climbing), else against the rangefinder beam at the first
    /// frame (the world is the body at the first frame; a drone rests level).
    fn up_world(&self) -> Vector3<f64> {
        if self.accel_sum.norm() > 1e-6 {
            self.accel_sum.normalize()
        } else {
            -self.cfg.rangefinder_dir_body
        }
    }

    /// A (map height, floor height) pair for the scale fit: the range along the beam, projected
    /// on the vertical (floor level) and taken to the camera, against the camera's height in
    /// map units — at the reading's time `at_us`, interpolated from the last tracked frame's
    /// height when the reading fell between that frame and this pose's time `t_us`.
    fn push_height(
        &mut self,
        body: BodyParts,
        up: &Vector3<f64>,
        range: f64,
        at_us: u64,
        t_us: u64,
    ) {
        self.heights_since_init += 1;
        let BodyParts { r_wb, cam, lever } = body;
        let mut z = cam.dot(up);
        if let Some((t0, z0)) = self.prev_height
            && t0 < at_us
            && at_us < t_us
        {
            z = z0 + (z - z0) * (at_us - t0) as f64 / (t_us - t0) as f64;
        }
        let cos = -(r_wb * self.cfg.rangefinder_dir_body).dot(up);
        if cos > 0.7 {
            self.heights.push(z, range * cos + lever.dot(up));
        }
    }

    /// After a tracked pose (`body` in the world whose up is `up`): add this frame's height
    /// pair and adopt a scale fit when it is more certain than the one in use (whose doubt
    /// grows with every keyframe, by its parallax `kf_parallax` against the keyframe threshold).
    fn update_scale(&mut self, kf_parallax: Option<f64>, body: BodyParts, up: &Vector3<f64>) {
        let now = self.last_t.unwrap_or(0);
        if let Some((r, at)) = self.cur_range {
            self.push_height(body, up, r, at, now);
        }
        self.prev_height = Some((now, body.cam.dot(up)));
        if let Some(p) = kf_parallax {
            let share = self.keyframe_share(p);
            if self.scale_fit.is_some() {
                self.keyframes_since_fit += share;
            }
            self.floor.keyframe(share);
        }
        let current = self
            .scale_fit
            .map(|(_, rel)| scale_doubt_after(rel, self.keyframes_since_fit))
            .unwrap_or(f64::INFINITY);
        let from_height = self.heights.estimate(self.cfg.range_sigma_m);
        let from_floor = self.floor.fit();
        // The window fit only starts the filter; the filter then learns from every frame.
        let window = self
            .imu_scale
            .confirmed()
            .filter(|_| !self.scale_filter.started());
        let kept = self.scale_filter.estimate();
        let in_use = self.scale_fit.map(|(m, _)| (m, current));
        let best = most_certain_fit(
            &[
                (from_height, FitSource::Height),
                (from_floor, FitSource::Floor),
                (window, FitSource::Window),
                (kept, FitSource::Filter),
            ],
            in_use,
        )
        .map(|(f, source)| (f, source == FitSource::Filter));
        if let Some(((m, rel), filtered)) = best
            && rel < current
        {
            if !self.scale_filter.started() {
                // Only a scale good enough to place the output with starts the filter.
                if rel <= self.cfg.max_scale_rel_sigma {
                    self.scale_filter.start(m, rel);
                }
            } else if !filtered {
                self.scale_filter.fuse_scale(m, rel);
            }
            self.scale_fit = Some((m, rel));
            self.keyframes_since_fit = 0.0;
            // While the map is young, its whole displacement is re-placed with the better
            // scale, not just what follows; later the map's own scale wanders, and each step
            // is scaled by the fit of its time.
            if self.heights_since_init <= REPLACE_FRAMES {
                self.placed_in_map = false;
            }
        }
    }

    /// A keyframe's parallax `p` against the keyframe threshold, at most one: a view too poor
    /// in corners to hold `max_features` makes a keyframe at every frame, and each adds
    /// little new map.
    fn keyframe_share(&self, p: f64) -> f64 {
        (p / self.deg(self.cfg.keyframe_parallax_deg)).min(1.0)
    }

    /// The scale the output is placed with and its relative 1σ: the filter's once it has
    /// started (its doubt reaches the output through [`ScaleFilter::output_step`], so a scale
    /// left uncertain by a turn on the spot, where the camera hardly moves, still places the
    /// output), before that the adopted fit's.
    fn scale_in_use(&self) -> Option<(f64, f64)> {
        self.scale_filter.scale().or_else(|| self.scale_now())
    }

    /// The adopted fit and its relative 1σ now; `None` while unknown or too uncertain.
    fn scale_now(&self) -> Option<(f64, f64)> {
        let (m, rel) = self.scale_fit?;
        let rel = scale_doubt_after(rel, self.keyframes_since_fit);
        (rel <= self.cfg.max_scale_rel_sigma).then_some((m, rel))
    }

    /// The position variance turning has added since the map was made (m²), with the claimed
    /// camera rotation `r_wc` and the scale `s` (metres per unit). Turning brings new points
    /// into the map from little baseline, and its position wanders by a fraction of the scene's
    /// depth per radian (yaw_in_place: 0.2 m after 90°), which no distance flown accounts for.
    fn turn_doubt(&mut self, r_wc: &Matrix3<f64>, s: f64) -> f64 {
        if let Some(r0) = self.turn_from {
            let turned = Rotation3::from_matrix_unchecked(r_wc * r0.transpose()).angle();
            let depth_m = s * self.median_depth;
            self.turn_var +=
                (TURN_DOUBT_OF_DEPTH * depth_m).powi(2) * (turned - TURN_JITTER_RAD).max(0.0);
        }
        self.turn_from = Some(*r_wc);
        self.turn_var
    }

    fn make_estimate(
        &mut self,
        t_us: u64,
        dt: Option<f64>,
        info: Option<Matrix6<f64>>,
        keyframe: bool,
    ) -> VoEstimate {
        let t_cb = self.cfg.body_from_camera.inverse();
        let t_wc = pose_to_isometry(&self.pose);
        let t_wb = t_wc * t_cb;
        let BodyParts {
            cam: p_int, lever, ..
        } = self.body_parts(&self.pose);
        let scale = self.scale_in_use();
        let metric_needed = self.cfg.require_metric_scale || self.range_seen;
        // Without a scale where metres are needed, nothing is claimed; the output waits and is
        // placed in metres, from the map's reference frame, once the scale is known.
        let s = match scale {
            Some((m, _)) => Some(m),
            None if !metric_needed => Some(1.0),
            None => None,
        };
        let tracking = info.is_some() && s.is_some();
        // A velocity needs this frame's and the previous frame's positions, both claimed.
        let velocity_ok = tracking && self.prev_claimed;
        self.prev_claimed = tracking;
        let scale_rel = scale.map(|(_, rel)| rel).unwrap_or(0.0);
        if let (true, Some(s)) = (tracking, s) {
            let filtered = self.scale_filter.started();
            if self.placed_in_map {
                if filtered {
                    // Past steps re-scaled by what the filter learnt since: the position
                    // moves, the velocity does not.
                    let fix = self.scale_filter.take_output_fix();
                    self.out_cam += fix;
                    self.prev_out_pos += fix;
                }
                let d = p_int - self.prev_internal_cam;
                let step = if filtered {
                    self.scale_filter.output_step(&d)
                } else {
                    self.scale_doubt_m += scale_rel * s * d.norm();
                    s * d
                };
                self.out_cam += step;
                self.path_since_init += step.norm();
            } else {
                let d = p_int - self.int_at_init;
                let placed = self.out_at_init
                    + if filtered {
                        self.scale_filter.restart_output();
                        self.scale_filter.output_step(&d)
                    } else {
                        s * d
                    };
                self.path_since_init += (placed - self.out_cam).norm();
                self.out_cam = placed;
                self.placed_in_map = true;
                // Re-placed whole with this scale: its doubt covers all of it.
                self.scale_doubt_m = if filtered {
                    0.0
                } else {
                    scale_rel * self.path_since_init
                };
            }
            // Only claimed positions advance the output's anchor in the map: while the pose
            // is held back (the scale too doubtful, a frozen picture) the map still follows
            // the motion, and the first claim after places all of it.
            self.prev_internal_cam = p_int;
        }
        let s = s.unwrap_or(1.0);
        let out_pos = self.out_cam + lever;
        let pose = Isometry3::from_parts(Translation3::from(out_pos), t_wb.rotation);
        let velocity = match (dt, velocity_ok) {
            (Some(dt), true) if dt > 0.0 => (out_pos - self.prev_out_pos) / dt,
            _ => Vector3::zeros(),
        };
        // Smoothed: a velocity from two frames' positions jitters by tenths of a m/s.
        if let (true, true, Some(dt)) = (velocity_ok, self.held_since_us.is_none(), dt) {
            let a = (dt / HOLD_VELOCITY_SMOOTHING_S).min(1.0);
            self.claimed_velocity += (velocity - self.claimed_velocity) * a;
        }
        self.prev_out_pos = out_pos;
        let info = if tracking { info } else { None };
        let scale_doubt = self.scale_doubt_m;

        let num_tracks = self.tracks.len();
        let num_landmarks = self.tracks.iter().filter(|t| t.landmark.is_some()).count();
        let num_inliers = self.tracks.iter().filter(|t| t.inlier).count();
        let (pose_covariance, velocity_covariance, quality) =
            match info.and_then(|h| h.try_inverse()) {
                Some(cov_cw) => {
                    let r_wc = t_wc.rotation.to_rotation_matrix().into_inner();
                    // ξ of world→camera (left) → world position/rotation of the camera.
                    let mut j = Matrix6::zeros();
                    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-r_wc));
                    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&(-r_wc));
                    // The camera's position in metres, then camera → body: p_b = p_c + lever,
                    // the lever (metres) turning with the camera.
                    let mut c = j * cov_cw * j.transpose();
                    for r in 0..3 {
                        for k in 0..6 {
                            c[(r, k)] *= s;
                            c[(k, r)] *= s;
                        }
                    }
                    let mut jb = Matrix6::identity();
                    jb.fixed_view_mut::<3, 3>(0, 3)
                        .copy_from(&(-lever.cross_matrix()));
                    let mut c = jb * c * jb.transpose();
                    let local_pos = c.fixed_view::<3, 3>(0, 0).into_owned();
                    let drift = self.cfg.drift_per_distance * self.path_since_init;
                    self.rot_var += 1e-8;
                    let turn_var = self.turn_doubt(&r_wc, s);
                    for k in 0..3 {
                        c[(k, k)] +=
                            drift * drift + scale_doubt * scale_doubt + turn_var + self.carried_var;
                        c[(k + 3, k + 3)] += self.rot_var;
                    }
                    let pos = c.fixed_view::<3, 3>(0, 0) + self.scale_filter.output_variance();
                    c.fixed_view_mut::<3, 3>(0, 0).copy_from(&pos);
                    let vcov = match dt {
                        Some(dt) if dt > 0.0 && velocity_ok => local_pos * (2.0 / (dt * dt)),
                        _ => Matrix3::identity() * LOST_POS_VAR,
                    };
                    let q_in = (num_inliers as f64 / 80.0).min(1.0);
                    let q = (100.0 * q_in).round().clamp(1.0, 100.0) as u8;
                    let var = c[(0, 0)].max(c[(1, 1)]).max(c[(2, 2)]);
                    self.last_claim = Some((var, t_us));
                    (c, vcov, q)
                }
                None => {
                    let mut c = Matrix6::identity() * LOST_POS_VAR;
                    for k in 3..6 {
                        c[(k, k)] = LOST_ROT_VAR;
                    }
                    (c, Matrix3::identity() * LOST_POS_VAR, 0)
                }
            };
        let state = if self.frozen_frames >= 2 {
            TrackingState::Lost
        } else if self.held_since_us.is_some() && self.state == TrackingState::Tracking {
            TrackingState::RotationOnly
        } else {
            self.state
        };
        VoEstimate {
            t_us,
            pose,
            velocity,
            pose_covariance,
            velocity_covariance,
            quality,
            reset_counter: self.reset_counter,
            state,
            scale: match scale {
                Some((m, rel)) => ScaleStatus::Metric {
                    metres_per_unit: m,
                    relative_spread: rel,
                },
                None => ScaleStatus::Unknown,
            },
            num_tracks,
            num_landmarks,
            num_inliers,
            keyframe,
            points: self
                .tracks
                .iter()
                .map(|t| TrackedPoint {
                    px: t.px,
                    id: t.id,
                    age: t.age,
                    inlier: t.inlier,
                    has_depth: t.landmark.is_some(),
                })
                .collect(),
        }
    }
}

/// Rotation of camera bearings from the frame at `from_us` to the one at `to_us` (`f_cur = R
/// f_prev` for a distant point), integrated from the gyro over the whole interval: each
/// sample's rate holds until the next, `held` (the last sample before this batch) covers the
/// start. Integrating only between the batch's own samples would miss one IMU period per
/// frame — a tenth of every turn at 400 Hz and 30 frames per second. `None` without samples.
pub fn predict_camera_rotation(
    imu: &[ImuSample],
    (from_us, to_us): (u64, u64),
    held: Option<ImuSample>,
    body_from_camera: &Isometry3<f64>,
) -> Option<Rotation3<f64>> {
    if (held.is_none() && imu.is_empty()) || to_us <= from_us {
        return None;
    }
    let mut r_b = Rotation3::identity(); // body_prev ← body_cur
    for_each_held(imu, held, (from_us, to_us), |s, h| {
        r_b *= Rotation3::new(Vector3::from(s.gyro) * h);
    });
    let r_bc = body_from_camera.rotation.to_rotation_matrix();
    // cam_cur ← cam_prev = R_cb · (body_prev ← body_cur)ᵀ · R_bc.
    Some(r_bc.inverse() * r_b.inverse() * r_bc)
}

/// Splits (`from_us`, `to_us`] (`from_us < to_us`) into the spans over which one IMU sample
/// holds — each sample until the next, `held` (the last sample before this batch, else the
/// batch's first) before the first — and calls `f(sample, seconds)` for each, in order.
pub(crate) fn for_each_held(
    imu: &[ImuSample],
    held: Option<ImuSample>,
    (from_us, to_us): (u64, u64),
    mut f: impl FnMut(&ImuSample, f64),
) {
    let Some(mut cur) = held.or_else(|| imu.first().copied()) else {
        return;
    };
    let mut t = from_us;
    for s in imu {
        let ts = s.t_us.clamp(t, to_us);
        f(&cur, (ts - t) as f64 * 1e-6);
        t = ts;
        cur = *s;
    }
    f(&cur, (to_us - t) as f64 * 1e-6);
}

/// Camera rotation (cam_now ← cam_then) integrated from the gyro since a reference frame.
#[derive(Clone, Copy, Debug, Default)]
struct GyroSince {
    /// `None` before the first restart or after a frame without IMU samples.
    r: Option<Rotation3<f64>>,
    elapsed_s: f64,
}

/// Disagreement between the map's and the gyro's rotation tolerated at once: the gyro's noise
/// over a second is ~0.1°, the map's rotation error of a good fit a fraction of a degree…
const GYRO_AGREE_RAD: f64 = 3.0 * std::f64::consts::PI / 180.0;
/// …plus an unmodelled gyro bias of up to this, per second since the reference.
const GYRO_BIAS_RAD_S: f64 = 1.0 * std::f64::consts::PI / 180.0;
/// A five-point rotation further than this from the gyro's is not taken at initialisation.
const INIT_GYRO_AGREE_RAD: f64 = 0.5 * std::f64::consts::PI / 180.0;

impl GyroSince {
    fn restart(&mut self) {
        self.r = Some(Rotation3::identity());
        self.elapsed_s = 0.0;
    }

    /// One frame further: `r_pred` is cam_cur ← cam_prev from the gyro.
    fn advance(&mut self, r_pred: Option<&Rotation3<f64>>, dt_s: f64) {
        self.r = match (self.r, r_pred) {
            (Some(r), Some(p)) => Some(p * r),
            _ => None,
        };
        self.elapsed_s += dt_s;
    }

    /// Whether a rotation cam_now ← cam_then from vision is within the gyro's tolerance of the
    /// gyro's own (true where there is no gyro to compare with).
    fn agrees(&self, vision: &Rotation3<f64>) -> bool {
        let tol = GYRO_AGREE_RAD + GYRO_BIAS_RAD_S * self.elapsed_s;
        self.departure(vision).is_none_or(|d| d <= tol)
    }

    /// The angle between a rotation from vision and the gyro's, rad (`None` without a gyro).
    fn departure(&self, vision: &Rotation3<f64>) -> Option<f64> {
        self.r.map(|g| (vision * g.inverse()).angle())
    }
}

/// Median (reorders `v`); 0 for an empty slice.
pub(crate) fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let m = v.len() / 2;
    *v.select_nth_unstable_by(m, f64::total_cmp).1
}

/// Whether two frames are the same picture (a frozen camera): compares a coarse level.
fn frame_identical(a: &Pyramid, b: &Pyramid) -> bool {
    let l = (a.num_levels() - 1).min(2);
    let (x, y) = (a.level(l), b.level(l));
    x.data == y.data
}

fn pose_to_isometry(p: &PoseCw) -> Isometry3<f64> {
    let r = UnitQuaternion::from_matrix(&p.r);
    Isometry3::from_parts(Translation3::from(p.t), r).inverse()
}

/// A camera pose taken apart for the body (see [`Vo::body_parts`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct BodyParts {
    /// Rotation world ← body.
    pub r_wb: Matrix3<f64>,
    /// Camera centre, map units.
    pub cam: Vector3<f64>,
    /// Body centre less camera centre, metres, world frame.
    pub lever: Vector3<f64>,
}

/// World → camera for a body pose and the body → camera extrinsic.
fn camera_pose_from_body(t_wb: &Isometry3<f64>, t_bc: &Isometry3<f64>) -> PoseCw {
    let t_cw = (t_wb * t_bc).inverse();
    PoseCw {
        r: t_cw.rotation.to_rotation_matrix().into_inner(),
        t: t_cw.translation.vector,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gyro_yaw_left_moves_the_scene_right_in_a_forward_camera() {
        // Body FLU (z up); camera looking along body x: cam x = −body y, cam y = −body z.
        let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let t_bc = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
        );
        // 0.1 rad of yaw to the left (positive about body z) over 10 ms.
        let imu: Vec<ImuSample> = (0..11)
            .map(|k| ImuSample {
                t_us: 1000 * k,
                gyro: [0.0, 0.0, 10.0],
                accel: [0.0, 0.0, 9.81],
            })
            .collect();
        let ahead = |rc: Rotation3<f64>| rc * Vector3::new(0.0, 0.0, 1.0);
        let check = |a: Vector3<f64>| {
            assert!(
                (a.x - 0.1f64.sin()).abs() < 1e-9 && a.y.abs() < 1e-12,
                "{a}"
            )
        };
        check(ahead(
            predict_camera_rotation(&imu, (0, 10_000), None, &t_bc).unwrap(),
        ));
        // A batch that starts and ends inside the frame interval (samples at 2…8 ms): the
        // previous batch's rate covers the start, the last sample's the end.
        let inner = &imu[2..9];
        let rc = predict_camera_rotation(inner, (0, 10_000), Some(imu[1]), &t_bc);
        check(ahead(rc.unwrap()));
        assert!(predict_camera_rotation(&[], (0, 10_000), None, &t_bc).is_none());
    }
}
