//! Plant integration beside the engine: a Modbus TCP server for the cell's
//! PLC ([`modbus`]), an MQTT link to the plant's broker with an on-disk
//! outbox so that no weld is lost while the broker is away ([`publisher`],
//! [`outbox`]), and the plant's view of many stations ([`collector`]).
//! It reads the engine's snapshots and a copy of its events on its own
//! named threads (a tokio runtime) and sends the engine only commands; the
//! engine knows nothing of it and never waits for it.

pub mod collector;
pub mod modbus;
pub mod mqtt;
pub mod outbox;
pub mod publisher;
pub mod view;

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crossbeam_channel::{Receiver, Sender};
use serde::Serialize;
use tokio::sync::{mpsc, watch};

use crate::engine::{Command, Event, SnapshotFeed};
use mqtt::{BrokerUrl, ConnectOptions};
use view::StationStatus;

/// The plant link could not start, or a setting is wrong.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    /// A broker URL is malformed.
    #[error("MQTT URL {url:?}: {message}")]
    Url {
        /// The URL, without any user info.
        url: String,
        /// What was expected.
        message: String,
    },
    /// The credentials could not be read (never quoted).
    #[error("MQTT credentials from {source_name}: {message}")]
    Credentials {
        /// The file or "the environment".
        source_name: String,
        /// What was expected.
        message: String,
    },
    /// TLS could not be set up.
    #[error("MQTT TLS: {0}")]
    Tls(String),
    /// The Modbus address could not be bound.
    #[error("Modbus server: cannot listen on {addr}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The outbox folder could not be used.
    #[error("MQTT outbox")]
    Outbox(#[from] outbox::OutboxError),
    /// A plant setting of the station file is wrong.
    #[error("{file}: field `{field}`: {message}")]
    Setting {
        /// The station file.
        file: String,
        /// The field (`plc.modbus`, `plant.mqtt`).
        field: &'static str,
        /// What was expected.
        message: String,
    },
    /// The engine's event tap could not start.
    #[error(transparent)]
    Engine(#[from] crate::engine::EngineError),
    /// A thread or the runtime could not start.
    #[error("plant link: cannot start its threads")]
    Thread(#[from] std::io::Error),
}

/// The Modbus server's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ModbusOptions {
    /// Where to listen (port 0: any free port, see [`PlantLink::modbus_addr`]).
    pub addr: SocketAddr,
    /// Accept writes to the holding registers.
    pub write: bool,
}

/// The MQTT link's settings.
#[derive(Debug, Clone)]
pub struct MqttLinkOptions {
    /// Broker and the station's prefix.
    pub url: BrokerUrl,
    /// Credentials and TLS.
    pub connect: ConnectOptions,
    /// The weld journal whose records are forwarded (none: the engine's
    /// `weld_recorded` events are).
    pub journal: Option<PathBuf>,
    /// The outbox folder (default: `<journal>.outbox`, or
    /// `plant-outbox/<station>` without a journal).
    pub outbox_dir: Option<PathBuf>,
}

/// What the plant link does.
#[derive(Debug, Clone, Default)]
pub struct PlantOptions {
    /// The Modbus TCP server, if any.
    pub modbus: Option<ModbusOptions>,
    /// The MQTT link, if any.
    pub mqtt: Option<MqttLinkOptions>,
}

impl PlantOptions {
    /// The link a station file's `[plc]` and `[plant]` ask for (`file`
    /// names it in errors), forwarding `journal`'s records; credentials
    /// from the environment or `[plant] credentials_file`.
    pub fn from_config(
        config: &crate::config::StationConfig,
        file: &str,
        journal: Option<&std::path::Path>,
    ) -> Result<Self, PlantError> {
        let setting = |field: &'static str, message: String| PlantError::Setting {
            file: file.to_owned(),
            field,
            message,
        };
        let plc = config.plc.clone().unwrap_or_default();
        let modbus = match plc.modbus.as_deref().map(str::trim) {
            Some(text) if !text.is_empty() => Some(ModbusOptions {
                addr: text.parse().map_err(|_| {
                    setting(
                        "plc.modbus",
                        format!("expected ADDR:PORT such as 127.0.0.1:1502, found {text:?}"),
                    )
                })?,
                write: plc.modbus_write,
            }),
            _ => None,
        };
        let link = config.plant.clone().unwrap_or_default();
        let mqtt = match link.mqtt.as_deref().map(str::trim) {
            Some(text) if !text.is_empty() => {
                let url = BrokerUrl::parse(text, false).map_err(|e| match e {
                    PlantError::Url { message, .. } => setting("plant.mqtt", message),
                    other => other,
                })?;
                Some(MqttLinkOptions {
                    url,
                    connect: ConnectOptions {
                        credentials: mqtt::Credentials::from_env_or_file(
                            link.credentials_file.as_deref(),
                        )?,
                        ca_file: link.ca_file.clone(),
                    },
                    journal: journal.map(std::path::Path::to_path_buf),
                    outbox_dir: None,
                })
            }
            _ => None,
        };
        Ok(Self { modbus, mqtt })
    }

    /// Nothing configured: no listener, no connection.
    pub fn is_empty(&self) -> bool {
        self.modbus.is_none() && self.mqtt.is_none()
    }
}

/// Counters the link keeps for the UI and the command line.
#[derive(Debug, Default)]
pub struct PlantState {
    /// Connected to the broker now.
    pub mqtt_connected: AtomicBool,
    /// Records waiting in the outbox.
    pub outbox: AtomicUsize,
    /// Records the broker acknowledged since start.
    pub acked: AtomicU64,
    /// The last connection problem, one line (never a credential).
    pub last_error: Mutex<Option<String>>,
}

/// A report of the link for the UI and the command line.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PlantReport {
    /// Where the Modbus server listens.
    pub modbus: Option<SocketAddr>,
    /// Modbus clients connected now.
    pub modbus_clients: usize,
    /// The broker and prefix.
    pub mqtt: Option<String>,
    /// Connected to the broker now.
    pub mqtt_connected: bool,
    /// Records waiting in the outbox.
    pub outbox: usize,
    /// Records the broker acknowledged since start.
    pub acked: u64,
    /// The last connection problem.
    pub last_error: Option<String>,
}

/// The running plant link; stopping it (or dropping it) publishes the
/// station `offline` and gives waiting welds a moment to go out.
pub struct PlantLink {
    thread: Option<JoinHandle<()>>,
    stop: watch::Sender<Option<tokio::time::Instant>>,
    state: Arc<PlantState>,
    plc: Option<Arc<modbus::PlcShared>>,
    modbus_addr: Option<SocketAddr>,
    mqtt: Option<String>,
}

/// How often the station status (and the Modbus image) is refreshed.
pub const SAMPLE_EVERY: Duration = Duration::from_millis(50);
/// A heartbeat that has not moved for this long: the engine is not running.
const STALLED_AFTER: Duration = Duration::from_secs(1);

impl PlantLink {
    /// Starts the configured servers and links on the engine's snapshots
    /// (`feed`), a copy of its events (`events`, for alarms and welds) and
    /// its command channel (Modbus writes).
    pub fn start(
        feed: SnapshotFeed,
        events: Option<Receiver<Event>>,
        commands: Sender<Command>,
        options: PlantOptions,
    ) -> Result<Self, PlantError> {
        let station = options
            .mqtt
            .as_ref()
            .map_or_else(|| "station".to_owned(), |m| m.url.station().to_owned());
        let state = Arc::new(PlantState::default());
        let job = Arc::new(AtomicU32::new(0));
        let (status_tx, status_rx) = watch::channel(Arc::new(StationStatus::starting(&station)));
        let listener =
            match &options.modbus {
                Some(m) => Some(std::net::TcpListener::bind(m.addr).map_err(|source| {
                    PlantError::Bind {
                        addr: m.addr,
                        source,
                    }
                })?),
                None => None,
            };
        let modbus_addr = listener.as_ref().and_then(|l| l.local_addr().ok());
        let plc = options.modbus.as_ref().map(|m| {
            Arc::new(modbus::PlcShared {
                status: status_rx.clone(),
                write: m.write,
                job: job.clone(),
                commands: commands.clone(),
                clients: AtomicUsize::new(0),
            })
        });
        let link = match &options.mqtt {
            Some(m) => Some(make_link(m, &station, state.clone())?),
            None => None,
        };
        let (inbox_tx, inbox_rx) = mpsc::unbounded_channel();
        if let Some(events) = events {
            spawn_event_bridge(events, inbox_tx)?;
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("ylgs-plant-io")
            .enable_all()
            .build()?;
        let (stop, stop_rx) = watch::channel(None);
        let sampler = Sampler {
            feed,
            station: station.clone(),
            job,
            state: state.clone(),
        };
        let plc2 = plc.clone();
        let thread = std::thread::Builder::new()
            .name("ylgs-plant".into())
            .spawn(move || {
                runtime.block_on(async move {
                    tokio::spawn(sampler.run(status_tx));
                    if let (Some(l), Some(p)) = (listener, plc2) {
                        tokio::spawn(modbus::serve(l, p));
                    }
                    // The link's clean stop (final status acknowledged,
                    // DISCONNECT written, the broker's close) is awaited
                    // here, inside `block_on`, with its own bounds.
                    match link {
                        Some(link) => link.run(status_rx, inbox_rx, stop_rx).await,
                        None => wait_stop(stop_rx).await,
                    }
                });
                // Only the sampler and the Modbus server are left to cut off.
                runtime.shutdown_timeout(Duration::from_millis(200));
            })?;
        if let Some(a) = modbus_addr {
            tracing::info!(
                "Modbus TCP server on {a} ({})",
                if options.modbus.as_ref().is_some_and(|m| m.write) {
                    "holding registers writable"
                } else {
                    "read-only"
                }
            );
        }
        Ok(Self {
            thread: Some(thread),
            stop,
            state,
            plc,
            modbus_addr,
            mqtt: options.mqtt.as_ref().map(|m| m.url.to_string()),
        })
    }

    /// Starts what `options` configure on a running engine (none: `None`):
    /// its snapshots, a tap of its events when MQTT is on, its commands.
    pub fn attach(
        handle: &mut crate::engine::EngineHandle,
        options: PlantOptions,
    ) -> Result<Option<Self>, PlantError> {
        if options.is_empty() {
            return Ok(None);
        }
        let events = if options.mqtt.is_some() {
            Some(handle.tap_events()?)
        } else {
            None
        };
        Self::start(handle.feed(), events, handle.sender(), options).map(Some)
    }

    /// Where the Modbus server listens (with the port chosen for port 0).
    pub fn modbus_addr(&self) -> Option<SocketAddr> {
        self.modbus_addr
    }

    /// The link's state now.
    pub fn report(&self) -> PlantReport {
        PlantReport {
            modbus: self.modbus_addr,
            modbus_clients: self
                .plc
                .as_ref()
                .map_or(0, |p| p.clients.load(Ordering::Relaxed)),
            mqtt: self.mqtt.clone(),
            mqtt_connected: self.state.mqtt_connected.load(Ordering::Relaxed),
            outbox: self.state.outbox.load(Ordering::Relaxed),
            acked: self.state.acked.load(Ordering::Relaxed),
            last_error: self.state.last_error.lock().ok().and_then(|e| e.clone()),
        }
    }

    /// Stops: sends what waits in the outbox for up to `drain` (what is
    /// not acknowledged by then stays in the outbox for the next start;
    /// a broker away meanwhile is tried again until then), publishes the
    /// station `offline` with its counts and waits for the broker's PUBACK
    /// of it and for the DISCONNECT to be written (a few seconds more at
    /// most, with a warning naming what did not happen), then closes the
    /// listeners.
    pub fn stop(mut self, drain: Duration) -> PlantReport {
        self.shutdown(drain);
        self.report()
    }

    fn shutdown(&mut self, drain: Duration) {
        let deadline = tokio::time::Instant::now() + drain;
        self.stop.send_replace(Some(deadline));
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("plant link: its thread panicked");
        }
    }
}

impl Drop for PlantLink {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(1));
    }
}

async fn wait_stop(mut stop: watch::Receiver<Option<tokio::time::Instant>>) {
    while stop.borrow().is_none() {
        if stop.changed().await.is_err() {
            return;
        }
    }
}

/// The MQTT link of these options: client options with the last will,
/// the outbox and where welds come from.
fn make_link(
    m: &MqttLinkOptions,
    station: &str,
    state: Arc<PlantState>,
) -> Result<publisher::Link, PlantError> {
    let topics = publisher::Topics {
        status: m.url.topic("status"),
        weld: m.url.topic("weld"),
        alarm: m.url.topic("alarm"),
    };
    let will = view::offline_will(station);
    let client_id = format!("ylgs-{station}-{}", std::process::id());
    let options = mqtt::client_options(
        &m.url,
        &client_id,
        &m.connect,
        Some((topics.status.clone(), will)),
    )?;
    let dir = m.outbox_dir.clone().unwrap_or_else(|| match &m.journal {
        Some(j) => outbox::outbox_dir_for(j),
        None => PathBuf::from("plant-outbox").join(station),
    });
    let ob = outbox::Outbox::open(&dir)?;
    let source = match &m.journal {
        Some(j) => publisher::Source::Journal(outbox::JournalTail::open(j, &ob, station)),
        None => publisher::Source::Events,
    };
    if !ob.is_empty() {
        tracing::info!(
            "MQTT outbox {}: {} weld(s) from before wait for the broker",
            dir.display(),
            ob.len()
        );
    }
    Ok(publisher::Link::new(
        options, station, topics, ob, source, state,
    ))
}

/// A named thread that forwards the alarm and weld events of the engine's
/// event tap to the link (it ends with the engine or the link).
fn spawn_event_bridge(
    events: Receiver<Event>,
    inbox: mpsc::UnboundedSender<publisher::Inbox>,
) -> Result<(), std::io::Error> {
    std::thread::Builder::new()
        .name("ylgs-plant-events".into())
        .spawn(move || {
            for e in events.iter() {
                let msg = match &e {
                    Event::Alarm { change, alarm } => {
                        publisher::Inbox::Alarm(publisher::alarm_message(change, alarm))
                    }
                    Event::WeldRecorded { .. } => {
                        publisher::Inbox::Weld(serde_json::to_value(&e).unwrap_or_default())
                    }
                    _ => continue,
                };
                if inbox.send(msg).is_err() {
                    return;
                }
            }
        })?;
    Ok(())
}

/// Turns the engine's snapshots into the station status every
/// [`SAMPLE_EVERY`]: what Modbus serves and MQTT publishes.
struct Sampler {
    feed: SnapshotFeed,
    station: String,
    job: Arc<AtomicU32>,
    state: Arc<PlantState>,
}

impl Sampler {
    async fn run(self, tx: watch::Sender<Arc<StationStatus>>) {
        let mut every = tokio::time::interval(SAMPLE_EVERY);
        every.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut last: Option<(u64, std::time::Instant)> = None;
        loop {
            every.tick().await;
            let Some(s) = self.feed.latest() else {
                continue;
            };
            let now = std::time::Instant::now();
            let running = match last {
                Some((seq, at)) if seq == s.seq => now - at < STALLED_AFTER,
                _ => {
                    last = Some((s.seq, now));
                    true
                }
            };
            let job = self.job.load(Ordering::Relaxed);
            let mut st = StationStatus::from_snapshot(&s, running, &self.station, job);
            st.outbox = self.state.outbox.load(Ordering::Relaxed);
            tx.send_replace(Arc::new(st));
        }
    }
}
