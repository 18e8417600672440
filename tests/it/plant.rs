//! The plant link with real parts: a Mosquitto broker started here on a
//! loopback port, pymodbus and paho-mqtt clients (tests/plant_clients.py,
//! in the venv `scripts/setup.sh test` makes) against `ylgs run` on the
//! simulated station, and `ylgs plant` over two stations at once.

use crate::support;

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use serde_json::Value;
use support::{tmp, ylgs};

/// The tests here each run engines in real time: one at a time.
static SERIAL: Mutex<()> = Mutex::new(());

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn python() -> PathBuf {
    let p = support::repo(".cache/plant-venv/bin/python");
    assert!(
        p.is_file(),
        "{} is missing: run scripts/setup.sh test",
        p.display()
    );
    p
}

fn clients() -> Command {
    let mut c = Command::new(python());
    c.arg(support::repo("tests/plant_clients.py"));
    c
}

/// A Mosquitto broker on 127.0.0.1 with persistence (a restart keeps
/// retained messages and persistent sessions, as a plant's broker does).
struct Broker {
    conf: PathBuf,
    port: u16,
    child: Option<Child>,
}

impl Broker {
    fn new(dir: &Path) -> Self {
        Self::with(dir, "allow_anonymous true\n")
    }

    /// A broker with these extra configuration lines (after `listener`).
    fn with(dir: &Path, extra: &str) -> Self {
        // Started as root, mosquitto runs as its own user: let it save there.
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o777)).unwrap();
        let port = free_port();
        let conf = dir.join("mosquitto.conf");
        std::fs::write(
            &conf,
            format!(
                "listener {port} 127.0.0.1\n{extra}persistence true\n\
                 persistence_location {}/\n",
                dir.display(),
            ),
        )
        .unwrap();
        let mut b = Self {
            conf,
            port,
            child: None,
        };
        b.start();
        b
    }

    fn start(&mut self) {
        let child = Command::new("/usr/sbin/mosquitto")
            .arg("-c")
            .arg(&self.conf)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("/usr/sbin/mosquitto: run scripts/setup.sh test");
        self.child = Some(child);
        let t = Instant::now();
        while TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "mosquitto did not listen"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGTERM (the broker saves its state), then wait.
    fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            Command::new("kill")
                .args(["-TERM", &c.id().to_string()])
                .status()
                .ok();
            c.wait().ok();
        }
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().ok();
            c.wait().ok();
        }
    }
}

/// A paho subscriber with a persistent session, writing every message of
/// `topic` as a JSON line; stopped by creating its stop file.
struct Collector {
    out: PathBuf,
    stop: PathBuf,
    child: Child,
}

impl Collector {
    fn start(dir: &Path, port: u16, topic: &str, id: &str) -> Self {
        Self::start_with(dir, port, topic, id, &[])
    }

    /// With `PLANT_MQTT_*` variables for credentials and TLS.
    fn start_with(dir: &Path, port: u16, topic: &str, id: &str, env: &[(&str, &str)]) -> Self {
        let out = dir.join(format!("{id}.jsonl"));
        let stop = dir.join(format!("{id}.stop"));
        let child = clients()
            .envs(env.iter().copied())
            .args(["collect", &port.to_string(), topic, id])
            .arg(&out)
            .arg(&stop)
            .spawn()
            .unwrap();
        let c = Self { out, stop, child };
        // Subscribed (SUBACK), not merely connected: a message published
        // between the two would be missed.
        support::wait_for(
            &format!("the subscriber's SUBACK for {topic}"),
            Duration::from_secs(30),
            || c.lines().iter().any(|l| l.get("subscribed").is_some()),
        );
        c
    }

    fn lines(&self) -> Vec<Value> {
        std::fs::read_to_string(&self.out)
            .unwrap_or_default()
            .lines()
            .filter_map(|l| serde_json::from_str(l).ok())
            .collect()
    }

    fn finish(mut self) -> Vec<Value> {
        std::fs::write(&self.stop, b"").unwrap();
        self.child.wait().ok();
        self.lines()
    }
}

impl Drop for Collector {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}

fn modbus_probe(port: u16, extra: &[&str]) -> Value {
    let out = clients()
        .args(["modbus", &port.to_string()])
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// Record ids of a journal, as the station derives them.
fn journal_ids(journal: &Path, station: &str) -> Vec<String> {
    std::fs::read_to_string(journal)
        .unwrap()
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            let v: Value = serde_json::from_str(l).unwrap();
            v.get("id")
                .and_then(Value::as_str)
                .map_or_else(|| format!("{station}-{}", i + 1), str::to_owned)
        })
        .collect()
}

fn weld_ids(lines: &[Value], topic: &str) -> Vec<String> {
    lines
        .iter()
        .filter(|l| l["topic"] == topic)
        .filter_map(|l| l["payload"]["record_id"].as_str().map(str::to_owned))
        .collect()
}

/// What the run's output said, as it went.
#[derive(Default)]
struct Seen {
    welds: Vec<Value>,
    summary: Option<Value>,
    at_s: f64,
}

impl Seen {
    fn take(&mut self, v: Value) {
        if let Some(t) = v["at_s"].as_f64() {
            self.at_s = self.at_s.max(t);
        }
        match v["event"].as_str() {
            Some("weld_recorded") => self.welds.push(v),
            Some("summary") => self.summary = Some(v),
            _ => {}
        }
    }
}

fn check_modbus(probe: &Value, welds_before: &[Value], welds_after: usize) {
    let hb: Vec<i64> = probe["heartbeats"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    let step = |a: i64, b: i64| (b - a).rem_euclid(65_536);
    assert!(hb.windows(2).all(|w| step(w[0], w[1]) < 1000), "{hb:?}");
    assert!(
        step(hb[0], hb[hb.len() - 1]) > 0,
        "the heartbeat moves: {hb:?}"
    );
    assert_eq!(
        probe["status_bits"].as_u64().unwrap() & 1,
        1,
        "engine running"
    );
    let n = probe["welds"].as_u64().unwrap() as usize;
    assert!(
        (welds_before.len()..=welds_after).contains(&n),
        "Modbus says {n} welds; the run had {} then {welds_after}",
        welds_before.len()
    );
    let last = probe["last_welded_plus_one"].as_u64().unwrap();
    if n == welds_before.len() {
        let want = welds_before[n - 1]["hole_index"].as_u64().unwrap() + 1;
        assert_eq!(last, want, "last welded hole, index + 1");
    }
    assert_eq!(probe["write_scheme"]["exception"], 1, "{probe}");
    assert_eq!(probe["read_9999"]["exception"], 2, "{probe}");
    assert_eq!(probe["read_past_end"]["exception"], 2, "{probe}");
    // The torch's work angle with the tip (0.01°), unknown (65535) without;
    // no procedure in this station's folder: the last weld is not judged.
    let tip_valid = probe["status_bits"].as_u64().unwrap() & (1 << 8) != 0;
    let angle = probe["work_angle_cdeg"].as_u64().unwrap();
    let angle_sigma = probe["work_angle_sigma_cdeg"].as_u64().unwrap();
    if tip_valid {
        assert!(angle <= 9000 && angle_sigma < 65_535, "{probe}");
    } else {
        assert_eq!((angle, angle_sigma), (65_535, 65_535), "{probe}");
    }
    assert_eq!(probe["last_weld_verdict"], 0, "{probe}");
    assert_eq!(probe["malformed_closed"], true);
    assert!(probe["after_malformed"]["registers"].is_array(), "{probe}");
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_broker_outage_loses_no_weld_and_modbus_reads_the_run() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmp("plant-outage", "x").parent().unwrap().to_path_buf();
    let journal = dir.join("j.jsonl");
    std::fs::remove_file(&journal).ok();
    std::fs::remove_dir_all(dir.join("j.jsonl.outbox")).ok();
    let mut broker = Broker::new(&dir);
    let sub = Collector::start(&dir, broker.port, "ylgs/s1/#", "plant-outage-sub");
    let modbus = free_port();
    // No calibration on purpose: the station raises its `uncalibrated`
    // alarm at start, whatever calib/ holds.
    let calib = dir.join("calib-none");
    let run = support::spawn_run(&[
        "--seconds",
        "32",
        "--calib-dir",
        calib.to_str().unwrap(),
        "--journal",
        journal.to_str().unwrap(),
        "--modbus",
        &format!("127.0.0.1:{modbus}"),
        "--mqtt",
        &format!("mqtt://127.0.0.1:{}/ylgs/s1", broker.port),
    ]);
    let mut seen = Seen::default();
    let (mut probe, mut outage) = (None, (None, None));
    let started = Instant::now();
    while let Some(v) = run.next(Duration::from_secs(30)) {
        seen.take(v);
        if probe.is_none() && seen.welds.len() >= 2 {
            std::thread::sleep(Duration::from_millis(400));
            let before = seen.welds.clone();
            let p = modbus_probe(modbus, &[]);
            while let Ok((_, v)) = run.lines.try_recv() {
                seen.take(v);
            }
            probe = Some((p, before, seen.welds.len()));
        }
        // The broker goes down once Modbus has been probed, and comes back
        // once a weld was recorded in the outage (or, failing that, with
        // time left for the station to reconnect and flush).
        if outage.0.is_none() && probe.is_some() {
            broker.stop();
            outage.0 = Some(seen.at_s);
        }
        if let (Some(down), None) = outage {
            let weld_in_outage = seen
                .welds
                .iter()
                .map(|w| w["at_s"].as_f64().unwrap())
                .find(|&at| at > down);
            let queued = weld_in_outage.is_some_and(|at| seen.at_s >= (at + 1.0).max(down + 2.0));
            if queued || seen.at_s >= 24.0 {
                broker.start();
                outage.1 = Some(seen.at_s);
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "the run hangs"
        );
    }
    let out = run.child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (Some(down), Some(up)) = outage else {
        panic!(
            "the run ended (at {} s) before the broker came back: down at {:?}",
            seen.at_s, outage.0
        )
    };
    let in_outage = seen
        .welds
        .iter()
        .filter(|w| (down..up).contains(&w["at_s"].as_f64().unwrap()))
        .count();
    assert!(
        in_outage >= 1,
        "no weld while the broker was down ({down}–{up} s); welds at {:?}",
        seen.welds
            .iter()
            .map(|w| w["at_s"].clone())
            .collect::<Vec<_>>()
    );
    let (p, before, after) = probe.expect("two welds before the probe");
    check_modbus(&p, &before, after);

    check_published(&journal, &seen, sub, broker.port);
}

/// After the outage: every journal record published once, the alarm
/// published, and the clean stop's status (with the counts) retained.
fn check_published(journal: &Path, seen: &Seen, sub: Collector, port: u16) {
    let want = journal_ids(journal, "s1");
    // A weld in the run's last instant is journaled after its last line.
    assert!(want.len() >= seen.welds.len(), "every weld journaled");
    let holes: Vec<Value> = std::fs::read_to_string(journal)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap()["hole_id"].clone())
        .collect();
    for (w, h) in seen.welds.iter().zip(&holes) {
        assert_eq!(&w["hole"], h, "the journal in the events' order");
    }
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(10) {
        let got: std::collections::HashSet<String> =
            weld_ids(&sub.lines(), "ylgs/s1/weld").into_iter().collect();
        if want.iter().all(|id| got.contains(id)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let msgs = sub.finish();
    let got = weld_ids(&msgs, "ylgs/s1/weld");
    let distinct: std::collections::BTreeSet<&String> = got.iter().collect();
    let wanted: std::collections::BTreeSet<&String> = want.iter().collect();
    assert_eq!(distinct, wanted, "every journal record, once after dedup");
    let summary = seen.summary.as_ref().expect("a summary line");
    assert_eq!(summary["plant"]["outbox"], 0, "{summary}");
    assert!(
        msgs.iter()
            .any(|m| m["topic"] == "ylgs/s1/status" && m["payload"]["state"] == "running")
    );
    assert!(
        msgs.iter()
            .any(|m| m["topic"] == "ylgs/s1/alarm" && m["payload"]["kind"] == "uncalibrated"),
        "the uncalibrated alarm published"
    );
    let retained = clients()
        .args(["retained", &port.to_string(), "ylgs/s1/status"])
        .output()
        .unwrap();
    let r: Value = serde_json::from_slice(&retained.stdout).unwrap();
    assert_eq!(r["retain"], true, "{r}");
    assert_eq!(r["payload"]["state"], "offline", "a clean stop: {r}");
    assert_eq!(
        r["payload"]["welds"].as_u64(),
        Some(want.len() as u64),
        "{r}"
    );
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn the_plant_view_lists_two_stations_with_their_welds() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmp("plant-two", "x").parent().unwrap().to_path_buf();
    let broker = Broker::new(&dir);
    let url = |s: &str| format!("mqtt://127.0.0.1:{}/ylgs/{s}", broker.port);
    let modbus = free_port();
    let mut runs = Vec::new();
    for (s, extra) in [
        ("s1", vec![]),
        (
            "s2",
            vec![
                "--modbus".to_owned(),
                format!("127.0.0.1:{modbus}"),
                "--modbus-write".into(),
            ],
        ),
    ] {
        let j = dir.join(format!("{s}.jsonl"));
        std::fs::remove_file(&j).ok();
        std::fs::remove_dir_all(dir.join(format!("{s}.jsonl.outbox"))).ok();
        let mut args: Vec<String> = ["--seconds", "16", "--journal"]
            .iter()
            .map(|a| (*a).to_owned())
            .collect();
        args.extend([j.display().to_string(), "--mqtt".into(), url(s)]);
        args.extend(extra);
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        runs.push(support::spawn_run(&refs));
    }
    // The cell's PLC sets the job on station 2 once it runs.
    let t = Instant::now();
    while TcpStream::connect(("127.0.0.1", modbus)).is_err() {
        assert!(t.elapsed() < Duration::from_secs(30), "no Modbus server");
        std::thread::sleep(Duration::from_millis(100));
    }
    let p = modbus_probe(modbus, &["--write-job", "424242", "--write-scheme", "1"]);
    let plant = ylgs()
        .args(["plant", "--mqtt", &url("+"), "--json", "--seconds", "10"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    assert_eq!(p["write_job"]["ok"], true, "{p}");
    assert_eq!(p["write_scheme"]["ok"], true, "{p}");
    // The job reads back at once, high word first (the scheme once the
    // engine took it, on its next frame).
    let job = [424_242u32 >> 16, 424_242 & 0xFFFF];
    let regs = p["read_holding_after"]["registers"].as_array().unwrap();
    assert_eq!(
        regs[2..4],
        [Value::from(job[0]), Value::from(job[1])],
        "{p}"
    );
    let out = plant.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for mut r in runs {
        r.child.wait().ok();
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let summary: Value = text
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .find(|v| v["event"] == "summary")
        .unwrap_or_else(|| panic!("no summary in {text}"));
    let stations = summary["stations"].as_array().unwrap();
    let names: Vec<&str> = stations
        .iter()
        .filter_map(|s| s["station"].as_str())
        .collect();
    assert_eq!(names, vec!["ylgs/s1", "ylgs/s2"], "{summary}");
    for s in stations {
        assert!(s["welds"].as_u64().unwrap_or(0) >= 1, "{s}");
        assert!(s["welds_received"].as_u64().unwrap_or(0) >= 1, "{s}");
    }
    assert_eq!(stations[0]["job"], 0);
    assert_eq!(
        stations[1]["job"], 424_242,
        "the PLC's job number reaches the plant"
    );
    assert_eq!(stations[0]["scheme"], "ylgs");
    assert_eq!(stations[1]["scheme"], "aruco", "the PLC's scheme, in force");
}

/// A certificate authority and a server certificate for 127.0.0.1 (openssl).
fn tls_files(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let (ca_key, ca) = (dir.join("ca.key"), dir.join("ca.pem"));
    let (key, csr, cert) = (
        dir.join("server.key"),
        dir.join("server.csr"),
        dir.join("server.pem"),
    );
    let ext = dir.join("san.ext");
    std::fs::write(&ext, "subjectAltName=IP:127.0.0.1\n").unwrap();
    let openssl = |args: &[&std::ffi::OsStr]| {
        let out = Command::new("openssl")
            .args(args)
            .output()
            .expect("openssl");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let os = |s: &str| std::ffi::OsString::from(s);
    openssl(&[
        &os("req"),
        &os("-x509"),
        &os("-newkey"),
        &os("rsa:2048"),
        &os("-nodes"),
        &os("-days"),
        &os("2"),
        &os("-subj"),
        &os("/CN=ylgs test CA"),
        &os("-keyout"),
        ca_key.as_os_str(),
        &os("-out"),
        ca.as_os_str(),
    ]);
    openssl(&[
        &os("req"),
        &os("-newkey"),
        &os("rsa:2048"),
        &os("-nodes"),
        &os("-subj"),
        &os("/CN=127.0.0.1"),
        &os("-keyout"),
        key.as_os_str(),
        &os("-out"),
        csr.as_os_str(),
    ]);
    openssl(&[
        &os("x509"),
        &os("-req"),
        &os("-in"),
        csr.as_os_str(),
        &os("-CA"),
        ca.as_os_str(),
        &os("-CAkey"),
        ca_key.as_os_str(),
        &os("-CAcreateserial"),
        &os("-days"),
        &os("2"),
        &os("-extfile"),
        ext.as_os_str(),
        &os("-out"),
        cert.as_os_str(),
    ]);
    (ca, cert, key)
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_refusing_broker_keeps_the_welds_until_it_accepts_over_tls() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tmp("plant-auth", "x").parent().unwrap().to_path_buf();
    let (ca, cert, key) = tls_files(&dir);
    let passwd = dir.join("passwd");
    let password = "s3cret-Pw-7781";
    let ok = Command::new("mosquitto_passwd")
        .args(["-c", "-b"])
        .arg(&passwd)
        .args(["cell7", password])
        .status()
        .unwrap();
    assert!(ok.success());
    use std::os::unix::fs::PermissionsExt;
    for f in [&passwd, &key] {
        std::fs::set_permissions(f, std::fs::Permissions::from_mode(0o644)).unwrap();
    }
    let broker = Broker::with(
        &dir,
        &format!(
            "allow_anonymous false\npassword_file {}\ncafile {}\ncertfile {}\nkeyfile {}\n",
            passwd.display(),
            ca.display(),
            cert.display(),
            key.display()
        ),
    );
    let station = dir.join("station.toml");
    std::fs::write(
        &station,
        format!(
            "{}\n[plant]\nmqtt = \"mqtts://127.0.0.1:{}/ylgs/tls\"\nca_file = \"{}\"\n",
            include_str!("../../calib/sim-station.toml"),
            broker.port,
            ca.display()
        ),
    )
    .unwrap();
    let journal = dir.join("j.jsonl");
    std::fs::remove_file(&journal).ok();
    std::fs::remove_dir_all(dir.join("j.jsonl.outbox")).ok();
    let run = |pass: &str, seconds: &str| {
        let out = ylgs()
            .args([
                "run",
                "--headless",
                "--json",
                "--seconds",
                seconds,
                "--station",
            ])
            .arg(&station)
            .arg("--journal")
            .arg(&journal)
            .env("YLGS_MQTT_USERNAME", "cell7")
            .env("YLGS_MQTT_PASSWORD", pass)
            .env("RUST_LOG", "debug")
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert!(out.status.success(), "{stderr}");
        assert!(!stderr.contains(pass), "the password is logged: {stderr}");
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let summary: Value = stdout
            .lines()
            .filter_map(|l| serde_json::from_str::<Value>(l).ok())
            .find(|v| v["event"] == "summary")
            .unwrap();
        (summary, stderr)
    };
    // Refused (wrong password): the run welds, the welds wait.
    let (refused, stderr) = run("wrong-password", "8");
    let welds = journal_ids(&journal, "tls");
    assert!(!welds.is_empty(), "no weld in 8 s");
    assert_eq!(refused["plant"]["outbox"], welds.len(), "{refused}");
    assert_eq!(refused["plant"]["acked"], 0);
    assert!(stderr.contains("cannot connect"), "{stderr}");
    // Accepted: the next run sends them first.
    let env = [
        ("PLANT_MQTT_USERNAME", "cell7"),
        ("PLANT_MQTT_PASSWORD", password),
        ("PLANT_MQTT_CA", ca.to_str().unwrap()),
    ];
    let sub = Collector::start_with(&dir, broker.port, "ylgs/tls/#", "plant-auth-sub", &env);
    let (accepted, _) = run(password, "2");
    let t = Instant::now();
    let want = journal_ids(&journal, "tls");
    while t.elapsed() < Duration::from_secs(10) {
        let got: std::collections::HashSet<String> = weld_ids(&sub.lines(), "ylgs/tls/weld")
            .into_iter()
            .collect();
        if want.iter().all(|id| got.contains(id)) {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    let got: std::collections::BTreeSet<String> = weld_ids(&sub.finish(), "ylgs/tls/weld")
        .into_iter()
        .collect();
    assert_eq!(
        got,
        want.into_iter().collect(),
        "the waiting welds, over TLS"
    );
    assert_eq!(accepted["plant"]["outbox"], 0, "{accepted}");
}

/// Busy loops (`sh -c 'while :; do :; done'`), one per core, until dropped.
struct Busy(Vec<Child>);

impl Busy {
    fn every_core() -> Self {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self(
            (0..n)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .stdin(Stdio::null())
                        .spawn()
                        .unwrap()
                })
                .collect(),
        )
    }
}

impl Drop for Busy {
    fn drop(&mut self) {
        for c in &mut self.0 {
            c.kill().ok();
            c.wait().ok();
        }
    }
}

/// The broker's retained message of `topic` (`null`: none within 5 s).
fn retained(port: u16, topic: &str) -> Value {
    let out = clients()
        .args(["retained", &port.to_string(), topic])
        .output()
        .unwrap();
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
#[ignore = "end-to-end: make test runs it"]
fn a_station_stopped_on_a_busy_machine_leaves_its_counts_retained() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let dir = support::tmp_dir("plant-busy");
    let mut broker = Broker::new(&dir);
    let url = format!("mqtt://127.0.0.1:{}/ylgs/busy", broker.port);
    // Round 0: a plain stop. Round 1: the broker is away from second 3
    // and comes back only with the run's last line, so that the stop finds
    // the link disconnected and must reconnect within its drain (3 s).
    // Busy loops load every core from second 4, through the stop.
    const SECONDS: f64 = 6.0;
    for round in 0..2 {
        let journal = dir.join(format!("j{round}.jsonl"));
        std::fs::remove_file(&journal).ok();
        std::fs::remove_dir_all(dir.join(format!("j{round}.jsonl.outbox"))).ok();
        let run = support::spawn_run(&[
            "--seconds",
            &SECONDS.to_string(),
            "--journal",
            journal.to_str().unwrap(),
            "--mqtt",
            &url,
        ]);
        let mut at_s = 0.0f64;
        let mut outage = (false, false);
        let mut busy = None;
        while let Some(v) = run.next(Duration::from_secs(60)) {
            at_s = at_s.max(v["at_s"].as_f64().unwrap_or(0.0));
            if busy.is_none() && at_s >= SECONDS - 2.0 {
                busy = Some(Busy::every_core());
            }
            if round == 1 && !outage.0 && at_s >= SECONDS - 3.0 {
                broker.stop();
                outage.0 = true;
            }
            if round == 1 && outage.0 && !outage.1 && at_s >= SECONDS - 0.6 {
                broker.start();
                outage.1 = true;
            }
        }
        let out = run.child.wait_with_output().unwrap();
        drop(busy);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "round {round}: {stderr}");
        assert!(round == 0 || outage.1, "round {round} ended at {at_s} s");
        assert!(
            !stderr.contains("the broker publishes the last will"),
            "round {round}: {stderr}"
        );
        let welds = journal_ids(&journal, "busy").len() as u64;
        let r = retained(broker.port, "ylgs/busy/status");
        assert_eq!(r["payload"]["state"], "offline", "round {round}: {r}");
        assert_eq!(
            r["payload"]["welds"].as_u64(),
            Some(welds),
            "round {round}: the retained status is the clean stop's (not the will): {r}"
        );
    }
}
