//! `ylgs plant`: a subscriber to every station under a prefix with a `+`
//! station level. It keeps each station's retained status, the welds it
//! has seen (deduplicated by record id, as every consumer must) and its
//! alarms, and renders them as a table or as JSON.

use std::collections::{BTreeMap, HashSet, VecDeque};
use std::time::Duration;

use rumqttc::{AsyncClient, Event, Packet, QoS};
use serde::Serialize;

use super::PlantError;
use super::mqtt::{BrokerUrl, ConnectOptions, client_options};
use super::view::{StationStatus, unix_now_s};

/// Alarm messages kept per station.
const ALARMS_KEPT: usize = 20;

/// One station as the plant sees it.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StationEntry {
    /// Its topic prefix (`ylgs/s1`).
    pub station: String,
    /// Its newest status, if one came.
    pub status: Option<StationStatus>,
    /// When that status came, seconds since the Unix epoch.
    pub status_received_unix_s: Option<f64>,
    /// Distinct weld records received.
    pub welds_received: usize,
    /// Weld messages that repeated a record id already received.
    pub duplicates: usize,
    /// The newest weld record received.
    pub last_weld: Option<serde_json::Value>,
    /// The newest alarm messages, oldest first.
    pub alarm_messages: VecDeque<serde_json::Value>,
    #[serde(skip)]
    record_ids: HashSet<String>,
}

/// Every station seen under the prefix.
#[derive(Debug, Clone, Default)]
pub struct PlantView {
    /// The prefix's levels (`ylgs`, `+`).
    levels: Vec<String>,
    /// By station prefix.
    pub stations: BTreeMap<String, StationEntry>,
    /// Messages that could not be read, one line each (the newest few).
    pub problems: VecDeque<String>,
}

impl PlantView {
    /// A view of the stations under a subscriber's prefix.
    pub fn new(prefix: &str) -> Self {
        Self {
            levels: prefix.split('/').map(str::to_owned).collect(),
            ..Self::default()
        }
    }

    /// The topic filters to subscribe to.
    pub fn filters(&self) -> Vec<String> {
        let p = self.levels.join("/");
        ["status", "weld", "alarm"]
            .iter()
            .map(|leaf| format!("{p}/{leaf}"))
            .collect()
    }

    /// Takes one message; returns the station it changed.
    pub fn on_message(&mut self, topic: &str, payload: &[u8]) -> Option<String> {
        let levels: Vec<&str> = topic.split('/').collect();
        if levels.len() != self.levels.len() + 1
            || !self
                .levels
                .iter()
                .zip(&levels)
                .all(|(f, l)| f == "+" || f == l)
        {
            return None;
        }
        let station = levels[..levels.len() - 1].join("/");
        let leaf = levels[levels.len() - 1];
        let parsed: Result<serde_json::Value, _> = serde_json::from_slice(payload);
        let Ok(v) = parsed else {
            self.problem(format!("{topic}: not JSON"));
            return None;
        };
        let e = self
            .stations
            .entry(station.clone())
            .or_insert_with(|| StationEntry {
                station: station.clone(),
                ..StationEntry::default()
            });
        match leaf {
            "status" => match serde_json::from_value::<StationStatus>(v.clone()) {
                Ok(s) => {
                    // The last will carries only the state: keep the rest.
                    let will = v.get("heartbeat").is_none();
                    match (&mut e.status, will) {
                        (Some(old), true) => old.state = s.state,
                        _ => e.status = Some(s),
                    }
                    e.status_received_unix_s = Some(unix_now_s());
                }
                Err(err) => {
                    self.problem(format!("{topic}: {err}", err = crate::util::Chain(&err)));
                    return None;
                }
            },
            "weld" => {
                let Some(id) = v.get("record_id").and_then(|r| r.as_str()) else {
                    self.problem(format!("{topic}: a weld without record_id"));
                    return None;
                };
                if e.record_ids.insert(id.to_owned()) {
                    e.welds_received += 1;
                    e.last_weld = Some(v);
                } else {
                    e.duplicates += 1;
                    return None;
                }
            }
            "alarm" => {
                if e.alarm_messages.len() >= ALARMS_KEPT {
                    e.alarm_messages.pop_front();
                }
                e.alarm_messages.push_back(v);
            }
            _ => return None,
        }
        Some(station)
    }

    fn problem(&mut self, line: String) {
        if self.problems.len() >= 20 {
            self.problems.pop_front();
        }
        self.problems.push_back(line);
    }

    /// One station as a JSON object.
    pub fn station_json(&self, station: &str) -> Option<serde_json::Value> {
        let e = self.stations.get(station)?;
        let s = e.status.as_ref();
        Some(serde_json::json!({
            "event": "station",
            "station": e.station,
            "state": s.map(|s| s.state.as_str()),
            "welds": s.map(|s| s.welds),
            "holes": s.map(|s| s.holes),
            "job": s.map(|s| s.job),
            "scheme": s.map(|s| s.scheme.map_or("", crate::kinds::Scheme::name)),
            "last_welded": s.and_then(|s| s.last_welded.as_ref().map(|h| h.id.clone())),
            "alarms": s.map(|s| s.alarms.iter().map(|a| a.message.clone()).collect::<Vec<_>>()),
            "outbox": s.map(|s| s.outbox),
            "welds_received": e.welds_received,
            "duplicates": e.duplicates,
            "last_weld": e.last_weld,
            "status_received_unix_s": e.status_received_unix_s,
        }))
    }

    /// Every station, as the final line.
    pub fn summary_json(&self) -> serde_json::Value {
        let stations: Vec<serde_json::Value> = self
            .stations
            .keys()
            .filter_map(|k| self.station_json(k))
            .collect();
        serde_json::json!({"event": "summary", "stations": stations})
    }

    /// The terminal table.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<20} {:<9} {:>13} {:>8} {:>7} {:<10} {}\n",
            "station", "state", "welds/holes", "received", "job", "last weld", "alarms"
        );
        for e in self.stations.values() {
            let s = e.status.clone().unwrap_or_default();
            let last = s.last_welded.as_ref().map_or("-".into(), |h| h.id.clone());
            // The count and the newest alarm, cut to fit a line.
            let alarms = match s.alarms.last() {
                None => "-".to_owned(),
                Some(a) => {
                    let m: String = a.message.chars().take(48).collect();
                    let cut = if m.len() < a.message.len() { "…" } else { "" };
                    format!("{}: {m}{cut}", s.alarms.len())
                }
            };
            let state = if e.status.is_some() {
                s.state.as_str()
            } else {
                "?"
            };
            out.push_str(&format!(
                "{:<20} {:<9} {:>13} {:>8} {:>7} {:<10} {}\n",
                e.station,
                state,
                format!("{}/{}", s.welds, s.holes),
                e.welds_received,
                s.job,
                last,
                alarms
            ));
        }
        out
    }
}

/// How the watch ended.
#[derive(Debug)]
pub struct WatchEnd {
    /// The stations seen.
    pub view: PlantView,
    /// It connected to the broker at least once.
    pub connected: bool,
    /// The last connection error, if any.
    pub last_error: Option<String>,
}

/// Subscribes to every station under `url`'s prefix for `duration` (or
/// until `stop` says so), calling `on_change` with each station whose
/// state changed. A named `client_id` asks for a persistent session (the
/// broker keeps QoS 1 welds for this subscriber while it is away).
pub async fn watch(
    url: &BrokerUrl,
    connect: &ConnectOptions,
    client_id: Option<&str>,
    duration: Option<Duration>,
    on_change: &mut dyn FnMut(&PlantView, &str),
) -> Result<WatchEnd, PlantError> {
    let id = client_id.map_or_else(
        || format!("ylgs-plant-{}", std::process::id()),
        str::to_owned,
    );
    let mut options = client_options(url, &id, connect, None)?;
    options.set_clean_session(client_id.is_none());
    let mut view = PlantView::new(&url.prefix);
    let deadline = duration.map(|d| tokio::time::Instant::now() + d);
    let (client, mut eventloop) = AsyncClient::new(options, 64);
    let (mut connected, mut last_error) = (false, None);
    loop {
        let next = match deadline {
            Some(d) => match tokio::time::timeout_at(d, eventloop.poll()).await {
                Ok(ev) => ev,
                Err(_) => break,
            },
            None => eventloop.poll().await,
        };
        match next {
            Ok(Event::Incoming(Packet::ConnAck(_))) => {
                connected = true;
                last_error = None;
                for f in view.filters() {
                    if let Err(e) = client.try_subscribe(f.as_str(), QoS::AtLeastOnce) {
                        tracing::warn!(
                            "MQTT: cannot subscribe to {f}: {e}",
                            e = crate::util::Chain(&e)
                        );
                    }
                }
            }
            Ok(Event::Incoming(Packet::Publish(p))) => {
                if let Some(station) = view.on_message(&p.topic, &p.payload) {
                    on_change(&view, &station);
                }
            }
            Ok(_) => {}
            Err(e) => {
                let line = crate::util::chain(&e);
                if last_error.as_ref() != Some(&line) {
                    tracing::warn!("MQTT {url}: {line}; retrying");
                }
                last_error = Some(line);
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
        }
    }
    if let Err(e) = client.try_disconnect() {
        tracing::debug!(
            "MQTT: the disconnect was not sent: {e}",
            e = crate::util::Chain(&e)
        );
    }
    Ok(WatchEnd {
        view,
        connected,
        last_error,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stations_are_keyed_by_their_level_and_welds_deduplicated() {
        let mut v = PlantView::new("ylgs/+");
        assert_eq!(
            v.filters(),
            vec!["ylgs/+/status", "ylgs/+/weld", "ylgs/+/alarm"]
        );
        let st = br#"{"station":"s1","state":"running","welds":2,"holes":61}"#;
        assert_eq!(
            v.on_message("ylgs/s1/status", st).as_deref(),
            Some("ylgs/s1")
        );
        let w = br#"{"record_id":"s1-1","hole_id":"A1"}"#;
        assert!(v.on_message("ylgs/s1/weld", w).is_some());
        assert!(v.on_message("ylgs/s1/weld", w).is_none(), "a duplicate");
        assert!(
            v.on_message("ylgs/s2/weld", br#"{"record_id":"s2-1"}"#)
                .is_some()
        );
        assert!(v.on_message("ylgs/s2/weld", b"{}").is_none());
        assert!(v.on_message("other/s1/status", st).is_none());
        assert!(v.on_message("ylgs/s1/x/status", st).is_none());
        v.on_message("ylgs/s1/status", br#"{"station":"s1","state":"offline"}"#);
        let s1 = &v.stations["ylgs/s1"];
        let st = s1.status.as_ref().unwrap();
        assert_eq!(
            (st.state.as_str(), st.welds),
            ("offline", 2),
            "the will keeps the rest"
        );
        assert_eq!((s1.welds_received, s1.duplicates), (1, 1));
        let sum = v.summary_json();
        assert_eq!(sum["stations"][0]["welds"], 2);
        assert_eq!(sum["stations"][1]["welds_received"], 1);
        assert!(v.table().contains("ylgs/s1"), "{}", v.table());
        assert_eq!(v.problems.len(), 1);
    }
}
