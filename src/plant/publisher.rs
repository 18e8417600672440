//! The station's MQTT link (`rumqttc`): `PREFIX/status` retained every
//! second and on change (the last will says `offline`), `PREFIX/weld` at
//! QoS 1 from the outbox, `PREFIX/alarm` as alarms change. Each connection
//! is a fresh client and session: on every connect the whole outbox is sent
//! again, and a record leaves the outbox only on the PUBACK of a publish of
//! that session. A broker that is down, restarted or refusing costs the
//! engine nothing: this runs on the plant's own threads.

use std::collections::{HashMap, HashSet, VecDeque};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use rumqttc::{AsyncClient, ConnectionError, Event, MqttOptions, Outgoing, Packet, QoS};
use tokio::sync::{mpsc, watch};
use tokio::time::Instant;

use super::PlantState;
use super::outbox::{JournalTail, Outbox, Pending};
use super::view::{AlarmLine, StationStatus, unix_now_s};

/// Weld publishes awaiting their PUBACK at once.
const WINDOW: usize = 32;
/// Status at least this often.
const STATUS_EVERY: Duration = Duration::from_secs(1);
/// Status on change at most this often.
const STATUS_MIN_GAP: Duration = Duration::from_millis(200);
/// The journal is read this often.
const TICK: Duration = Duration::from_millis(200);
/// Waits between connection attempts: from the first to the longest.
const BACKOFF: (Duration, Duration) = (Duration::from_millis(250), Duration::from_secs(2));
/// Alarm messages kept while the broker is away.
const ALARMS_KEPT: usize = 200;
/// A clean stop waits this long for the broker's PUBACK of the final
/// status (and for room to hand it to the client).
const FINAL_ACK_WITHIN: Duration = Duration::from_secs(3);
/// Then this long for DISCONNECT to be written and the broker to close
/// the connection (which it does once it has dropped the will).
const DISCONNECT_WITHIN: Duration = Duration::from_secs(2);
/// The final status waits this long for a sample taken after the stop.
const LAST_SAMPLE_WITHIN: Duration = Duration::from_secs(1);
/// A connection attempt under way when the drain deadline passes may end
/// for this long (a little over rumqttc's own 5 s connect timeout): a
/// broker that has accepted its CONNECT holds its will, and dropping the
/// connection then would fire it.
const CONNECT_GRACE: Duration = Duration::from_secs(6);

/// The session's events, as its poller task hands them over.
type EventRx = mpsc::UnboundedReceiver<Result<Event, ConnectionError>>;

/// What the engine's event tap gives the link.
#[derive(Debug)]
pub(super) enum Inbox {
    /// An alarm was raised, cleared or acknowledged (the message's JSON).
    Alarm(serde_json::Value),
    /// A weld was recorded (read from the journal; without one, this event
    /// is the record).
    Weld(serde_json::Value),
}

/// Where the link's welds come from.
pub(super) enum Source {
    /// The journal's lines.
    Journal(JournalTail),
    /// The engine's `weld_recorded` events (no journal).
    Events,
}

/// The link and what it keeps across connections.
pub(super) struct Link {
    pub options: MqttOptions,
    pub station: String,
    pub topics: Topics,
    pub outbox: Outbox,
    pub source: Source,
    pub state: Arc<PlantState>,
    alarms: VecDeque<Vec<u8>>,
    /// Stop when the outbox is empty or at this instant.
    drain: Option<Instant>,
    /// When the stop was asked.
    stop_asked: Option<Instant>,
    last_error: Option<String>,
}

/// The link's topics.
pub(super) struct Topics {
    pub status: String,
    pub weld: String,
    pub alarm: String,
}

/// Why a session ended.
enum End {
    Stopped,
    Lost { had_connected: bool },
}

/// What a publish carries, to tell its PUBACK apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tag {
    /// Nothing waits for its PUBACK (a periodic status, an alarm).
    Untracked,
    /// The outbox record of this sequence number.
    Weld(u64),
    /// A clean stop's final status.
    Final,
}

/// How a wait on the session's events ended.
enum Pumped {
    /// What was waited for happened.
    Done,
    /// The connection ended first (why).
    Closed(String),
    /// The bound ran out first.
    TimedOut,
}

/// What tells each publish's PUBACK apart: publishes are tagged in the
/// order they were handed to this session's client, which is the order of
/// its `Outgoing::Publish` events.
struct Session {
    client: AsyncClient,
    connected: bool,
    /// The tag of each publish handed over and not yet given a packet id.
    fifo: VecDeque<Tag>,
    /// A publish held back by a packet-id collision (rumqttc sends it once
    /// the id is free, with an `Outgoing::Publish` of that id).
    parked: Option<(u16, Tag)>,
    by_pkid: HashMap<u16, u64>,
    in_flight: HashSet<u64>,
    last_status: Option<Instant>,
    last_key: Option<StationStatus>,
    /// The packet id of the final status, once it was written.
    final_pkid: Option<u16>,
    /// The broker acknowledged the final status.
    final_acked: bool,
    /// A clean stop is under way: nothing more is handed to the client.
    closing: bool,
    /// rumqttc wrote (and flushed) the DISCONNECT.
    disconnect_sent: bool,
}

impl Session {
    fn new(client: AsyncClient) -> Self {
        Self {
            client,
            connected: false,
            fifo: VecDeque::new(),
            parked: None,
            by_pkid: HashMap::new(),
            in_flight: HashSet::new(),
            last_status: None,
            last_key: None,
            final_pkid: None,
            final_acked: false,
            closing: false,
            disconnect_sent: false,
        }
    }

    /// Hands a QoS 1 publish to the client without waiting; `tag`: the
    /// outbox record it carries.
    fn publish(&mut self, topic: &str, retain: bool, payload: Vec<u8>, tag: Option<u64>) -> bool {
        let ok = self
            .client
            .try_publish(topic, QoS::AtLeastOnce, retain, payload)
            .is_ok();
        if ok {
            self.fifo.push_back(tag.map_or(Tag::Untracked, Tag::Weld));
        }
        ok
    }

    /// Hands the final status (QoS 1, retained) to the client, waiting for
    /// room in its request channel until `until`; false when there was none.
    async fn publish_final(&mut self, topic: &str, payload: Vec<u8>, until: Instant) -> bool {
        let send = self.client.publish(topic, QoS::AtLeastOnce, true, payload);
        let ok = matches!(tokio::time::timeout_at(until, send).await, Ok(Ok(())));
        if ok {
            self.fifo.push_back(Tag::Final);
        }
        ok
    }

    fn on_outgoing_publish(&mut self, pkid: u16) {
        let tag = match self.parked {
            Some((p, t)) if p == pkid => {
                self.parked = None;
                t
            }
            _ => self.fifo.pop_front().unwrap_or(Tag::Untracked),
        };
        match tag {
            Tag::Weld(seq) => {
                self.by_pkid.insert(pkid, seq);
            }
            Tag::Final => {
                self.by_pkid.remove(&pkid);
                self.final_pkid = Some(pkid);
            }
            Tag::Untracked => {}
        }
    }

    fn on_collision(&mut self, pkid: u16) {
        let tag = self.fifo.pop_front().unwrap_or(Tag::Untracked);
        self.parked = Some((pkid, tag));
    }

    /// The outbox record a PUBACK acknowledges, if any (the final status's
    /// PUBACK sets `final_acked`).
    fn on_puback(&mut self, pkid: u16) -> Option<u64> {
        if self.final_pkid == Some(pkid) {
            self.final_pkid = None;
            self.final_acked = true;
            return None;
        }
        let seq = self.by_pkid.remove(&pkid)?;
        self.in_flight.remove(&seq);
        Some(seq)
    }
}

struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

impl Link {
    /// A link on these options (the last will already set).
    pub fn new(
        options: MqttOptions,
        station: &str,
        topics: Topics,
        outbox: Outbox,
        source: Source,
        state: Arc<PlantState>,
    ) -> Self {
        state.outbox.store(outbox.len(), Ordering::Relaxed);
        Self {
            options,
            station: station.to_owned(),
            topics,
            outbox,
            source,
            state,
            alarms: VecDeque::new(),
            drain: None,
            stop_asked: None,
            last_error: None,
        }
    }

    /// Runs until stopped: connect, publish, reconnect with backoff.
    pub async fn run(
        mut self,
        mut status: watch::Receiver<Arc<StationStatus>>,
        mut inbox: mpsc::UnboundedReceiver<Inbox>,
        mut stop: watch::Receiver<Option<Instant>>,
    ) {
        let mut wait = BACKOFF.0;
        self.read_journal();
        loop {
            match self.session(&mut status, &mut inbox, &mut stop).await {
                End::Stopped => return,
                End::Lost { had_connected } => {
                    if had_connected {
                        wait = BACKOFF.0;
                    }
                }
            }
            if self.drain.is_some_and(|d| Instant::now() >= d) {
                return;
            }
            // Stopping: try again soon, until the drain deadline, for a
            // clean last status.
            if self.drain.is_some() {
                wait = BACKOFF.0;
            }
            let until = Instant::now() + wait;
            let until = self.drain.map_or(until, |d| d.min(until));
            tokio::select! {
                () = tokio::time::sleep_until(until) => {}
                _ = stop.changed() => self.on_stop(&stop),
            }
            wait = (wait * 2).min(BACKOFF.1);
        }
    }

    fn on_stop(&mut self, stop: &watch::Receiver<Option<Instant>>) {
        let asked = *stop.borrow();
        self.drain = Some(asked.unwrap_or_else(Instant::now));
        self.stop_asked.get_or_insert_with(Instant::now);
    }

    /// One connection, from connect to its loss or a stop.
    async fn session(
        &mut self,
        status: &mut watch::Receiver<Arc<StationStatus>>,
        inbox: &mut mpsc::UnboundedReceiver<Inbox>,
        stop: &mut watch::Receiver<Option<Instant>>,
    ) -> End {
        let (client, mut eventloop) = AsyncClient::new(self.options.clone(), 256);
        let (ev_tx, mut ev_rx) = mpsc::unbounded_channel();
        let _poller = AbortOnDrop(tokio::spawn(async move {
            loop {
                let ev = eventloop.poll().await;
                let failed = ev.is_err();
                if ev_tx.send(ev).is_err() || failed {
                    return;
                }
            }
        }));
        let mut s = Session::new(client);
        let mut tick = tokio::time::interval(TICK);
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let (mut inbox_open, mut status_open, mut stop_open) = (true, true, true);
        loop {
            tokio::select! {
                ev = ev_rx.recv() => match ev {
                    Some(Ok(ev)) => self.on_event(&mut s, ev, status),
                    Some(Err(e)) => {
                        self.lost(&s, &crate::util::chain(&e));
                        return End::Lost { had_connected: s.connected };
                    }
                    None => return End::Lost { had_connected: s.connected },
                },
                _ = tick.tick() => {
                    self.read_journal();
                    if s.connected {
                        self.fill(&mut s);
                        if s.last_status.is_none_or(|t| t.elapsed() >= STATUS_EVERY) {
                            self.publish_status(&mut s, status);
                        }
                    }
                }
                changed = status.changed(), if status_open => match changed {
                    Ok(()) if s.connected => {
                        let key = status.borrow().change_key();
                        let due = s.last_status.is_none_or(|t| t.elapsed() >= STATUS_MIN_GAP);
                        if due && s.last_key.as_ref() != Some(&key) {
                            self.publish_status(&mut s, status);
                        }
                    }
                    Ok(()) => {}
                    Err(_) => status_open = false,
                },
                msg = inbox.recv(), if inbox_open => match msg {
                    Some(m) => {
                        self.on_inbox(m);
                        if s.connected {
                            self.fill(&mut s);
                        }
                    }
                    None => inbox_open = false,
                },
                changed = stop.changed(), if stop_open => {
                    if changed.is_err() {
                        stop_open = false;
                    }
                    self.on_stop(stop);
                    self.read_journal();
                }
            }
            if let Some(deadline) = self.drain {
                // The last snapshot reaches the status within two samples.
                let settled = self
                    .stop_asked
                    .is_some_and(|t| t.elapsed() >= 3 * super::SAMPLE_EVERY);
                let drained = settled && self.outbox.is_empty() && self.alarms.is_empty();
                if (s.connected && drained) || Instant::now() >= deadline {
                    if s.connected || self.connect_late(&mut s, status, &mut ev_rx).await {
                        self.finish(&mut s, status, &mut ev_rx).await;
                    }
                    return End::Stopped;
                }
            }
        }
    }

    fn lost(&mut self, s: &Session, why: &str) {
        self.state.mqtt_connected.store(false, Ordering::Relaxed);
        let line = if s.connected {
            format!(
                "MQTT: lost the broker ({why}); {} weld(s) wait in the outbox",
                self.outbox.len()
            )
        } else {
            format!("MQTT: cannot connect ({why}); retrying")
        };
        if self.last_error.as_deref() != Some(why) || s.connected {
            tracing::warn!("{line}");
        }
        self.last_error = Some(why.to_owned());
        if let Ok(mut e) = self.state.last_error.lock() {
            *e = Some(line);
        }
    }

    fn on_event(
        &mut self,
        s: &mut Session,
        ev: Event,
        status: &watch::Receiver<Arc<StationStatus>>,
    ) {
        match ev {
            Event::Incoming(Packet::ConnAck(_)) => {
                s.connected = true;
                self.state.mqtt_connected.store(true, Ordering::Relaxed);
                if self.last_error.take().is_some() {
                    tracing::info!(
                        "MQTT: connected; sending {} weld(s) from the outbox",
                        self.outbox.len()
                    );
                }
                if let Ok(mut e) = self.state.last_error.lock() {
                    *e = None;
                }
                self.publish_status(s, status);
                self.fill(s);
            }
            Event::Outgoing(Outgoing::Publish(pkid)) => s.on_outgoing_publish(pkid),
            Event::Outgoing(Outgoing::AwaitAck(pkid)) => s.on_collision(pkid),
            Event::Outgoing(Outgoing::Disconnect) => s.disconnect_sent = true,
            Event::Incoming(Packet::PubAck(ack)) => {
                if let Some(seq) = s.on_puback(ack.pkid) {
                    match tokio::task::block_in_place(|| self.outbox.remove(seq)) {
                        Ok(()) => {
                            self.state.acked.fetch_add(1, Ordering::Relaxed);
                        }
                        Err(e) => tracing::error!("MQTT outbox: {e}", e = crate::util::Chain(&e)),
                    }
                    self.state
                        .outbox
                        .store(self.outbox.len(), Ordering::Relaxed);
                    self.fill(s);
                }
            }
            _ => {}
        }
    }

    /// Hands waiting welds (up to the window) and alarms to the client
    /// (nothing once a clean stop is under way).
    fn fill(&mut self, s: &mut Session) {
        if s.closing {
            return;
        }
        let room = WINDOW.saturating_sub(s.in_flight.len());
        let next: Vec<Pending> = self
            .outbox
            .pending()
            .filter(|p| !s.in_flight.contains(&p.seq))
            .take(room)
            .cloned()
            .collect();
        for p in next {
            if !s.publish(&self.topics.weld, false, p.payload, Some(p.seq)) {
                break;
            }
            s.in_flight.insert(p.seq);
        }
        while let Some(a) = self.alarms.front() {
            if !s.publish(&self.topics.alarm, false, a.clone(), None) {
                break;
            }
            self.alarms.pop_front();
        }
    }

    fn publish_status(&mut self, s: &mut Session, status: &watch::Receiver<Arc<StationStatus>>) {
        let mut st = StationStatus::clone(&status.borrow());
        st.outbox = self.outbox.len();
        st.station.clone_from(&self.station);
        let Ok(payload) = serde_json::to_vec(&st) else {
            return;
        };
        if s.publish(&self.topics.status, true, payload, None) {
            s.last_status = Some(Instant::now());
            s.last_key = Some(st.change_key());
        }
    }

    fn on_inbox(&mut self, m: Inbox) {
        match m {
            Inbox::Alarm(mut v) => {
                v["station"] = self.station.clone().into();
                if let Ok(bytes) = serde_json::to_vec(&v) {
                    if self.alarms.len() >= ALARMS_KEPT {
                        self.alarms.pop_front();
                    }
                    self.alarms.push_back(bytes);
                }
            }
            Inbox::Weld(event) => match self.source {
                Source::Journal(_) => self.read_journal(),
                Source::Events => self.keep_event(event),
            },
        }
    }

    /// A `weld_recorded` event as an outbox record (no journal).
    fn keep_event(&mut self, mut v: serde_json::Value) {
        let now_ms = (unix_now_s() * 1000.0) as u64;
        let seq = now_ms.max(self.outbox.last_seq().map_or(0, |l| l + 1));
        let record_id = format!("{}-{seq}", self.station);
        v["record_id"] = record_id.clone().into();
        v["station"] = self.station.clone().into();
        v["time_unix_s"] = unix_now_s().into();
        let Ok(payload) = serde_json::to_vec(&v) else {
            return;
        };
        let p = Pending {
            seq,
            record_id,
            payload,
        };
        if let Err(e) = tokio::task::block_in_place(|| self.outbox.put(p)) {
            tracing::error!(
                "MQTT outbox: {e}; this weld is not forwarded",
                e = crate::util::Chain(&e)
            );
        }
        self.state
            .outbox
            .store(self.outbox.len(), Ordering::Relaxed);
    }

    fn read_journal(&mut self) {
        let Source::Journal(tail) = &mut self.source else {
            return;
        };
        let outbox = &mut self.outbox;
        if let Err(e) = tokio::task::block_in_place(|| tail.poll(outbox)) {
            tracing::error!("MQTT outbox: {e}", e = crate::util::Chain(&e));
        }
        self.state
            .outbox
            .store(self.outbox.len(), Ordering::Relaxed);
    }

    /// The drain deadline passed while this session was still connecting:
    /// lets the attempt end (up to [`CONNECT_GRACE`]); true when it
    /// connected, so that the stop is a clean one all the same.
    async fn connect_late(
        &mut self,
        s: &mut Session,
        status: &watch::Receiver<Arc<StationStatus>>,
        ev_rx: &mut EventRx,
    ) -> bool {
        let until = Instant::now() + CONNECT_GRACE;
        match self.pump(s, status, ev_rx, until, |s| s.connected).await {
            Pumped::Done => true,
            Pumped::Closed(why) => {
                self.lost(s, &why);
                false
            }
            Pumped::TimedOut => {
                tracing::warn!(
                    "MQTT: stopping without a clean last status: not connected within \
                     {CONNECT_GRACE:?} after the drain deadline"
                );
                false
            }
        }
    }

    /// Hands this session's events to [`Self::on_event`] until `done`
    /// holds, the connection ends (an error or the poller's end: after a
    /// DISCONNECT, the broker closing it is rumqttc's
    /// `MqttState(ConnectionAborted)`) or `until` passes.
    async fn pump(
        &mut self,
        s: &mut Session,
        status: &watch::Receiver<Arc<StationStatus>>,
        ev_rx: &mut EventRx,
        until: Instant,
        done: impl Fn(&Session) -> bool,
    ) -> Pumped {
        while !done(&*s) {
            match tokio::time::timeout_at(until, ev_rx.recv()).await {
                Ok(Some(Ok(ev))) => self.on_event(s, ev, status),
                Ok(Some(Err(e))) => return Pumped::Closed(crate::util::chain(&e)),
                Ok(None) => return Pumped::Closed("its event loop ended".into()),
                Err(_) => return Pumped::TimedOut,
            }
        }
        Pumped::Done
    }

    /// A clean stop: the last status (`offline`, with the counts) retained
    /// and acknowledged, then DISCONNECT written and the connection closed
    /// by the broker, which drops the will. Every wait is bounded; a bound
    /// that runs out is a warning naming what did not happen.
    async fn finish(
        &mut self,
        s: &mut Session,
        status: &mut watch::Receiver<Arc<StationStatus>>,
        ev_rx: &mut EventRx,
    ) {
        s.closing = true;
        if self.final_status(s, status, ev_rx).await {
            self.disconnect(s, status, ev_rx).await;
        }
        self.state.mqtt_connected.store(false, Ordering::Relaxed);
    }

    /// Publishes the last status from a sample taken after the stop and
    /// waits for its PUBACK; false when the connection ended first.
    async fn final_status(
        &mut self,
        s: &mut Session,
        status: &mut watch::Receiver<Arc<StationStatus>>,
        ev_rx: &mut EventRx,
    ) -> bool {
        let until = Instant::now() + FINAL_ACK_WITHIN;
        // The engine has stopped: a sample sent from now on is its last.
        drop(status.borrow_and_update());
        if !matches!(
            tokio::time::timeout(LAST_SAMPLE_WITHIN, status.changed()).await,
            Ok(Ok(()))
        ) {
            tracing::warn!(
                "MQTT: no status sample within {LAST_SAMPLE_WITHIN:?} of the stop; \
                 the final status has the counts of the one before"
            );
        }
        let mut last = status.borrow().offline();
        last.outbox = self.outbox.len();
        last.station.clone_from(&self.station);
        let payload = match serde_json::to_vec(&last) {
            Ok(p) => p,
            Err(e) => {
                tracing::warn!(
                    "MQTT: the final status cannot be encoded ({e}); not sent",
                    e = crate::util::Chain(&e)
                );
                return true;
            }
        };
        if !s.publish_final(&self.topics.status, payload, until).await {
            tracing::warn!(
                "MQTT: the final status found no room in the client's queue within \
                 {FINAL_ACK_WITHIN:?}; the retained status lacks this run's last counts"
            );
            return true;
        }
        match self.pump(s, status, ev_rx, until, |s| s.final_acked).await {
            Pumped::Done => true,
            Pumped::TimedOut => {
                tracing::warn!(
                    "MQTT: the broker did not acknowledge the final status within \
                     {FINAL_ACK_WITHIN:?}; it may keep an older retained status"
                );
                true
            }
            Pumped::Closed(why) => {
                tracing::warn!(
                    "MQTT: the connection ended ({why}) before the broker acknowledged \
                     the final status; the broker publishes the last will"
                );
                false
            }
        }
    }

    /// Sends DISCONNECT and waits until rumqttc has written it (its
    /// `Outgoing::Disconnect` comes after the flush) and then until the
    /// broker has closed the connection, all within [`DISCONNECT_WITHIN`].
    async fn disconnect(
        &mut self,
        s: &mut Session,
        status: &watch::Receiver<Arc<StationStatus>>,
        ev_rx: &mut EventRx,
    ) {
        let until = Instant::now() + DISCONNECT_WITHIN;
        if !matches!(
            tokio::time::timeout_at(until, s.client.disconnect()).await,
            Ok(Ok(()))
        ) {
            tracing::warn!(
                "MQTT: the DISCONNECT found no room in the client's queue within \
                 {DISCONNECT_WITHIN:?}; the broker publishes the last will"
            );
            return;
        }
        match self
            .pump(s, status, ev_rx, until, |s| s.disconnect_sent)
            .await
        {
            Pumped::Done => {}
            Pumped::TimedOut => {
                tracing::warn!(
                    "MQTT: the DISCONNECT was not written within {DISCONNECT_WITHIN:?}; \
                     the broker publishes the last will"
                );
                return;
            }
            Pumped::Closed(why) => {
                tracing::warn!(
                    "MQTT: the connection ended ({why}) before the DISCONNECT was \
                     written; the broker publishes the last will"
                );
                return;
            }
        }
        match self.pump(s, status, ev_rx, until, |_| false).await {
            Pumped::Closed(why) => {
                tracing::debug!("MQTT: disconnected cleanly (the broker closed: {why})");
            }
            Pumped::Done | Pumped::TimedOut => tracing::warn!(
                "MQTT: the DISCONNECT was written but the broker did not close the \
                 connection within {DISCONNECT_WITHIN:?}"
            ),
        }
    }
}

/// An `alarm` event as the message on `PREFIX/alarm`.
pub(super) fn alarm_message(
    change: &crate::engine::AlarmChange,
    alarm: &crate::engine::Alarm,
) -> serde_json::Value {
    let mut v = serde_json::to_value(AlarmLine::from_alarm(alarm)).unwrap_or_default();
    v["change"] = serde_json::to_value(change).unwrap_or_default();
    v["time_unix_s"] = unix_now_s().into();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn acks_are_matched_by_publish_order_and_collisions() {
        let (client, _eventloop) = AsyncClient::new(MqttOptions::new("t", "localhost", 1), 16);
        let mut s = Session::new(client);
        assert!(s.publish("a/status", true, b"{}".to_vec(), None));
        assert!(s.publish("a/weld", false, b"1".to_vec(), Some(10)));
        assert!(s.publish("a/weld", false, b"2".to_vec(), Some(11)));
        s.in_flight.extend([10, 11]);
        s.on_outgoing_publish(1);
        s.on_outgoing_publish(2);
        s.on_collision(2);
        assert_eq!(s.on_puback(1), None, "the status");
        assert_eq!(s.on_puback(2), Some(10));
        s.on_outgoing_publish(2);
        assert_eq!(
            s.on_puback(2),
            Some(11),
            "the collided publish, sent once its id was free"
        );
        assert_eq!(s.on_puback(2), None, "an ack is used once");
        assert!(s.in_flight.is_empty());
    }

    #[test]
    fn the_final_status_is_told_apart_by_its_puback() {
        let (client, _eventloop) = AsyncClient::new(MqttOptions::new("t", "localhost", 1), 16);
        let mut s = Session::new(client);
        assert!(s.publish("a/weld", false, b"1".to_vec(), Some(7)));
        s.in_flight.insert(7);
        // What `publish_final` records once the client took it.
        s.fifo.push_back(Tag::Final);
        s.on_outgoing_publish(1);
        s.on_outgoing_publish(2);
        assert_eq!(s.on_puback(2), None, "the final status is no weld");
        assert!(s.final_acked);
        assert_eq!(s.on_puback(1), Some(7));
        assert!(s.in_flight.is_empty());
    }

    #[test]
    fn a_final_status_held_by_a_collision_is_acked_once_sent() {
        let (client, _eventloop) = AsyncClient::new(MqttOptions::new("t", "localhost", 1), 16);
        let mut s = Session::new(client);
        assert!(s.publish("a/weld", false, b"1".to_vec(), Some(7)));
        s.fifo.push_back(Tag::Final);
        s.on_outgoing_publish(3);
        s.on_collision(3);
        assert_eq!(s.on_puback(3), Some(7));
        assert!(!s.final_acked, "not sent yet");
        s.on_outgoing_publish(3);
        assert_eq!(s.on_puback(3), None);
        assert!(s.final_acked);
    }
}
