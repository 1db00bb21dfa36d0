//! The companion computer's MAVLink connection: heartbeat, the external-nav stream (rate
//! limited, through the seeded sim-time fault model), and telemetry in as events.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavComponent, MavMessage, MavModeFlag, MavState, MavType,
};
use mavlink::{AsyncMavConnection, MavHeader};
use tokio::sync::broadcast;

use crate::error::BridgeError;
use crate::faults::{Fate, LinkFaults};
use crate::nav::{NavEstimate, NavFormat, RateLimiter, encode};
use crate::telemetry::Telemetry;

/// How the bridge identifies itself and how patient it is.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// Our system id: a companion computer shares its vehicle's (1).
    pub system_id: u8,
    /// MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY (197).
    pub component_id: u8,
    pub target_system: u8,
    pub target_component: u8,
    pub nav_format: NavFormat,
    /// Seeded link faults applied to the external-nav stream.
    pub faults: LinkFaults,
    /// How long one attempt waits for its acknowledgement (wall clock).
    pub ack_timeout: Duration,
    /// Attempts before a command or parameter set fails.
    pub attempts: u32,
    pub connect_timeout: Duration,
    /// Also send a heartbeat every wall-clock second (a real drone has no sim clock); the
    /// bench leaves it off and gets one per sim second from [`Bridge::advance`].
    pub wall_clock_heartbeat: bool,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        BridgeConfig {
            system_id: 1,
            component_id: MavComponent::MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY as u8,
            target_system: 1,
            target_component: 1,
            nav_format: NavFormat::VisionPosition,
            faults: LinkFaults::none(),
            ack_timeout: Duration::from_millis(1000),
            attempts: 3,
            connect_timeout: Duration::from_secs(10),
            wall_clock_heartbeat: false,
        }
    }
}

/// What became of one estimate offered to [`Bridge::send_nav`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavOutcome {
    /// Written to the link now.
    Sent,
    /// Held by a latency fault until this sim time, µs.
    Delayed(u64),
    /// Less than 20 ms of capture time after the last one sent: ArduPilot would drop it.
    RateLimited,
    Lost,
    Blackout,
}

/// Counters of the nav stream, for the run's metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NavStats {
    pub offered: u64,
    pub sent: u64,
    pub rate_limited: u64,
    pub lost: u64,
    pub blackout: u64,
}

struct SimSide {
    limiter: RateLimiter,
    faults: LinkFaults,
    /// Estimates held by latency, in delivery order: (deliver at µs, messages).
    queue: VecDeque<(u64, Vec<MavMessage>)>,
    next_heartbeat_us: u64,
    stats: NavStats,
}

pub(crate) struct Inner {
    pub(crate) conn: mavlink::AsyncConnection<MavMessage>,
    pub(crate) cfg: BridgeConfig,
    pub(crate) events: broadcast::Sender<Telemetry>,
    sim: Mutex<SimSide>,
    tasks: Mutex<Vec<tokio::task::AbortHandle>>,
    /// Bytes written to the link so far (see [`Bridge::bytes_sent`]).
    bytes_sent: std::sync::atomic::AtomicU64,
}

/// The link to one flight controller. Cheap to clone; all clones share the connection.
#[derive(Clone)]
pub struct Bridge {
    pub(crate) inner: Arc<Inner>,
}

impl Bridge {
    /// Connect by URL: `tcpout:127.0.0.1:5760` (SITL, the stand-in), `udpin:0.0.0.0:14550`,
    /// `udpout:127.0.0.1:14550`, or `serial:/dev/ttyACM0:921600` (feature `serial`).
    /// Spawns the reader (and, if asked, the heartbeat) on the current tokio runtime.
    pub async fn connect(url: &str, cfg: BridgeConfig) -> Result<Bridge, BridgeError> {
        let conn = tokio::time::timeout(
            cfg.connect_timeout,
            mavlink::connect_async::<MavMessage>(url),
        )
        .await
        .map_err(|_| BridgeError::ConnectTimeout {
            url: url.to_string(),
            after: cfg.connect_timeout,
        })?
        .map_err(|source| BridgeError::Connect {
            url: url.to_string(),
            source,
        })?;
        let (events, _) = broadcast::channel(4096);
        let sim = SimSide {
            limiter: RateLimiter::default(),
            faults: cfg.faults.clone(),
            queue: VecDeque::new(),
            next_heartbeat_us: 0,
            stats: NavStats::default(),
        };
        let bridge = Bridge {
            inner: Arc::new(Inner {
                conn,
                cfg,
                events,
                sim: Mutex::new(sim),
                tasks: Mutex::new(Vec::new()),
                bytes_sent: std::sync::atomic::AtomicU64::new(0),
            }),
        };
        // The reader ends when the link closes or the runtime shuts down.
        let inner = bridge.inner.clone();
        let reader = tokio::spawn(async move {
            loop {
                match inner.conn.recv().await {
                    Ok((header, msg)) => {
                        if let Some(ev) = Telemetry::from_mavlink(&header, &msg) {
                            let _ = inner.events.send(ev);
                        }
                    }
                    // A corrupt or unknown frame is skipped, as every MAVLink node does.
                    Err(mavlink::error::MessageReadError::Parse(_)) => continue,
                    Err(e) => {
                        let _ = inner.events.send(Telemetry::Disconnected {
                            reason: e.to_string(),
                        });
                        return;
                    }
                }
            }
        });
        bridge
            .inner
            .tasks
            .lock()
            .expect("bridge tasks")
            .push(reader.abort_handle());
        if bridge.inner.cfg.wall_clock_heartbeat {
            let weak = Arc::downgrade(&bridge.inner);
            let beat = tokio::spawn(async move {
                let mut tick = tokio::time::interval(Duration::from_secs(1));
                loop {
                    tick.tick().await;
                    let Some(inner) = weak.upgrade() else { return };
                    let _ = Bridge { inner }.send(&heartbeat()).await;
                }
            });
            bridge
                .inner
                .tasks
                .lock()
                .expect("bridge tasks")
                .push(beat.abort_handle());
        }
        Ok(bridge)
    }

    /// Stop the reader and heartbeat tasks; the link closes when the last clone is dropped.
    pub fn close(&self) {
        for t in self.inner.tasks.lock().expect("bridge tasks").drain(..) {
            t.abort();
        }
    }

    /// Telemetry events from now on. Subscribe before sending what they answer.
    pub fn subscribe(&self) -> broadcast::Receiver<Telemetry> {
        self.inner.events.subscribe()
    }

    pub fn config(&self) -> &BridgeConfig {
        &self.inner.cfg
    }

    pub fn nav_stats(&self) -> NavStats {
        self.inner.sim.lock().expect("bridge state").stats
    }

    /// Send one message now (commands bypass the fault model: they are the bench's control
    /// channel, not the stream under test).
    pub async fn send(&self, msg: &MavMessage) -> Result<(), BridgeError> {
        let header = MavHeader {
            system_id: self.inner.cfg.system_id as u32,
            component_id: self.inner.cfg.component_id,
            sequence: 0,
        };
        let n = self
            .inner
            .conn
            .send(&header, msg)
            .await
            .map_err(|e| BridgeError::Send(e.to_string()))?;
        self.inner
            .bytes_sent
            .fetch_add(n as u64, std::sync::atomic::Ordering::SeqCst);
        Ok(())
    }

    /// Bytes written to the link since it connected. A lockstep simulation hands this count
    /// to a flight controller it controls (the stand-in), which then reads MAVLink until it
    /// has that many bytes before stepping: loopback delivery timing then cannot change what
    /// a step sees.
    pub fn bytes_sent(&self) -> u64 {
        self.inner
            .bytes_sent
            .load(std::sync::atomic::Ordering::SeqCst)
    }

    /// Offer an estimate at sim time `now_us`: rate limit by capture time, then the fault
    /// model decides; due messages (this one and any held earlier) are written before return.
    pub async fn send_nav(
        &self,
        est: &NavEstimate,
        now_us: u64,
    ) -> Result<NavOutcome, BridgeError> {
        let outcome = {
            let mut s = self.inner.sim.lock().expect("bridge state");
            s.stats.offered += 1;
            if !s.limiter.admit(est.time_usec) {
                s.stats.rate_limited += 1;
                NavOutcome::RateLimited
            } else {
                match s.faults.offer(now_us) {
                    Fate::Lost => {
                        s.stats.lost += 1;
                        NavOutcome::Lost
                    }
                    Fate::Blackout => {
                        s.stats.blackout += 1;
                        NavOutcome::Blackout
                    }
                    Fate::DeliverAt(at) => {
                        s.queue
                            .push_back((at, encode(est, self.inner.cfg.nav_format)));
                        if at <= now_us {
                            NavOutcome::Sent
                        } else {
                            NavOutcome::Delayed(at)
                        }
                    }
                }
            }
        };
        self.flush(now_us).await?;
        Ok(outcome)
    }

    /// Advance the bridge's sim clock: a heartbeat each sim second, and held estimates that
    /// are now due. Call it every step (or at least every estimate period).
    pub async fn advance(&self, now_us: u64) -> Result<(), BridgeError> {
        let beat = {
            let mut s = self.inner.sim.lock().expect("bridge state");
            if now_us >= s.next_heartbeat_us {
                s.next_heartbeat_us = now_us + 1_000_000;
                true
            } else {
                false
            }
        };
        if beat {
            self.send(&heartbeat()).await?;
        }
        self.flush(now_us).await
    }

    async fn flush(&self, now_us: u64) -> Result<(), BridgeError> {
        let due: Vec<Vec<MavMessage>> = {
            let mut s = self.inner.sim.lock().expect("bridge state");
            let mut due = Vec::new();
            while s.queue.front().is_some_and(|(at, _)| *at <= now_us) {
                due.push(s.queue.pop_front().expect("front").1);
                s.stats.sent += 1;
            }
            due
        };
        for msgs in due {
            for m in &msgs {
                self.send(m).await?;
            }
        }
        Ok(())
    }
}

/// Our heartbeat: an onboard controller (the companion), not an autopilot.
pub fn heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}
