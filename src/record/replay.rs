//! Replay: a recording read by streaming (one chunk decompressed at a
//! time, whatever the file's size) and played back through replay devices
//! that implement the device traits, so the unchanged engine runs on it.
//! Each device call takes the next recorded outcome of its device; the
//! file's order is the order the engine made its calls in.

use std::collections::{BTreeMap, VecDeque};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};

use super::play::{Go, Mark, PlayFeed, Timeline};
use super::tape::{CameraCall, DeviceFacts, GalvoCall, RangeCall, ReadingRec, StateRec};
use super::{Attachment, RecordError, Topic, part_path, proto};
use crate::devices::{
    Camera, DeviceError, Frame, Galvo, GalvoLimits, GalvoState, RangeReading, Rangefinder,
};
use crate::geometry::GalvoCodes;

/// Which device a recorded call belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Device {
    Camera,
    Galvo,
    Rangefinder,
}

/// One recorded call.
enum Item {
    Frame { seq: u64, t_ns: u64, jpeg: Vec<u8> },
    Json(Vec<u8>),
}

/// What a streaming read met.
enum Step {
    /// A record was handled.
    More,
    /// The part ended cleanly.
    End,
}

/// Why the next record of a part could not be read (the MCAP library's
/// or the operating system's own words).
#[derive(Debug, thiserror::Error)]
enum ReadError {
    /// The bytes are not a valid MCAP record.
    #[error(transparent)]
    Mcap(#[from] mcap::McapError),
    /// The file could not be read.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// One part being read.
struct PartReader {
    path: PathBuf,
    file: File,
    reader: LinearReader,
    channels: BTreeMap<u16, Topic>,
}

impl PartReader {
    fn open(path: &Path) -> Result<Self, RecordError> {
        let file = File::open(path).map_err(|source| RecordError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
            reader: LinearReader::new(),
            channels: BTreeMap::new(),
        })
    }

    /// Reads up to the next record and hands it to `on`.
    fn step(
        &mut self,
        on: &mut dyn FnMut(&BTreeMap<u16, Topic>, mcap::records::Record<'_>),
    ) -> Result<Step, ReadError> {
        loop {
            let event = match self.reader.next_event() {
                None => return Ok(Step::End),
                Some(e) => e?,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => {
                    let got = self.file.read(self.reader.insert(n))?;
                    self.reader.notify_read(got);
                }
                LinearReadEvent::Record { opcode, data } => {
                    let rec = mcap::parse_record(opcode, data)?;
                    if let mcap::records::Record::Channel(c) = &rec
                        && let Some(t) = Topic::from_name(&c.topic)
                    {
                        self.channels.insert(c.id, t);
                    }
                    on(&self.channels, rec);
                    return Ok(Step::More);
                }
            }
        }
    }
}

/// What the start of a recording says: its attachments, the session's
/// facts and the devices'.
#[derive(Debug, Clone)]
pub struct Header {
    /// The attached files.
    pub attachments: Vec<Attachment>,
    /// The `ylgs.session` metadata.
    pub session: BTreeMap<String, String>,
    /// The devices as recorded.
    pub devices: DeviceFacts,
}

impl Header {
    /// An attachment by name.
    pub fn attachment(&self, name: &str) -> Option<&Attachment> {
        self.attachments.iter().find(|a| a.name == name)
    }
}

/// A recording being played: the parts read in order, the calls of each
/// device queued until it asks for them.
pub struct ReplaySource {
    first: PathBuf,
    part: u64,
    recording_id: String,
    reader: Option<PartReader>,
    queues: [VecDeque<Item>; 3],
    commands: VecDeque<Vec<u8>>,
    messages: u64,
    desyncs: u64,
    problem: Option<String>,
    /// The window's replay holds the next frame back (paused): the calls
    /// the engine makes meanwhile are not desyncs.
    held: bool,
    /// Keep the `/events` messages read (for [`ReplaySource::each_message`]).
    tap_events: bool,
    tapped: Vec<(Topic, u64, Vec<u8>)>,
}

fn q(d: Device) -> usize {
    match d {
        Device::Camera => 0,
        Device::Galvo => 1,
        Device::Rangefinder => 2,
    }
}

fn device_of(t: Topic) -> Option<Device> {
    match t {
        Topic::Image | Topic::CameraStatus => Some(Device::Camera),
        Topic::Galvo => Some(Device::Galvo),
        Topic::Rangefinder => Some(Device::Rangefinder),
        _ => None,
    }
}

impl ReplaySource {
    /// Opens a recording and reads its header (everything before the first
    /// message: attachments, session and device metadata).
    pub fn open(path: &Path) -> Result<(Self, Header), RecordError> {
        let invalid = |message: String| RecordError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let mut reader = PartReader::open(path)?;
        let mut attachments = Vec::new();
        let mut session = BTreeMap::new();
        let mut devices = None;
        let mut src = Self {
            first: path.to_path_buf(),
            part: 0,
            recording_id: String::new(),
            reader: None,
            queues: Default::default(),
            commands: VecDeque::new(),
            messages: 0,
            desyncs: 0,
            problem: None,
            held: false,
            tap_events: false,
            tapped: Vec::new(),
        };
        let mut first_message = false;
        while !first_message {
            let step = reader
                .step(&mut |channels, rec| match rec {
                    mcap::records::Record::Attachment { header, data, .. } => {
                        attachments.push(Attachment {
                            name: header.name.clone(),
                            media_type: header.media_type.clone(),
                            data: data.into_owned(),
                        });
                    }
                    mcap::records::Record::Metadata(m) if m.name == "ylgs.session" => {
                        session = m.metadata;
                    }
                    mcap::records::Record::Metadata(m) if m.name == "ylgs.devices" => {
                        devices = m.metadata.get("json").cloned();
                    }
                    mcap::records::Record::Message { header, data } => {
                        first_message = true;
                        src.route(channels, header, &data);
                    }
                    _ => {}
                })
                .map_err(|e| {
                    invalid(format!(
                        "is not a readable MCAP recording ({})",
                        crate::util::chain(&e).to_lowercase()
                    ))
                })?;
            if matches!(step, Step::End) {
                break;
            }
        }
        let devices = devices
            .ok_or_else(|| invalid("has no ylgs.devices metadata record before its first message: not a ylgs recording".into()))?;
        let devices: DeviceFacts = serde_json::from_str(&devices).map_err(|e| {
            invalid(format!(
                "ylgs.devices metadata: {e}",
                e = crate::util::Chain(&e)
            ))
        })?;
        src.recording_id = session.get("recording_id").cloned().unwrap_or_default();
        src.reader = Some(reader);
        Ok((
            src,
            Header {
                attachments,
                session,
                devices,
            },
        ))
    }

    fn route(
        &mut self,
        channels: &BTreeMap<u16, Topic>,
        header: mcap::records::MessageHeader,
        data: &[u8],
    ) {
        self.messages += 1;
        let Some(topic) = channels.get(&header.channel_id).copied() else {
            return;
        };
        if topic == Topic::Commands {
            self.commands.push_back(data.to_vec());
            return;
        }
        if topic == Topic::Events && self.tap_events {
            self.tapped.push((topic, header.log_time, data.to_vec()));
            return;
        }
        let Some(device) = device_of(topic) else {
            return;
        };
        let item = if topic == Topic::Image {
            match proto::decode(data) {
                Ok(img) => Item::Frame {
                    seq: u64::from(header.sequence),
                    t_ns: header.log_time,
                    jpeg: img.data.to_vec(),
                },
                Err(e) => {
                    self.problem.get_or_insert_with(|| crate::util::chain(&e));
                    return;
                }
            }
        } else {
            Item::Json(data.to_vec())
        };
        self.queues[q(device)].push_back(item);
    }

    /// Reads one more record; false at the recording's end (the last part
    /// read, or a part cut off).
    fn pump(&mut self) -> bool {
        let Some(mut reader) = self.reader.take() else {
            return false;
        };
        let mut msg = None;
        let step = reader.step(&mut |channels, rec| {
            if let mcap::records::Record::Message { header, data } = rec {
                msg = Some((channels.clone(), header, data.into_owned()));
            }
        });
        if let Some((channels, header, data)) = msg {
            self.route(&channels, header, &data);
        }
        match step {
            Ok(Step::More) => {
                self.reader = Some(reader);
                true
            }
            Ok(Step::End) => self.next_part(),
            Err(e) => {
                self.problem.get_or_insert_with(|| {
                    format!(
                        "{} is cut off or damaged after {} messages ({e}); replayed up to there",
                        reader.path.display(),
                        self.messages,
                        e = crate::util::Chain(&e)
                    )
                });
                false
            }
        }
    }

    /// Goes on with the next part of the same recording, if there is one.
    fn next_part(&mut self) -> bool {
        let path = part_path(&self.first, self.part + 1);
        if !path.is_file() {
            return false;
        }
        match Self::open(&path) {
            Ok((next, header))
                if header.session.get("recording_id") == Some(&self.recording_id) =>
            {
                self.part += 1;
                self.reader = next.reader;
                self.messages += next.messages;
                for (mine, theirs) in self.queues.iter_mut().zip(next.queues) {
                    mine.extend(theirs);
                }
                self.commands.extend(next.commands);
                true
            }
            _ => false,
        }
    }

    /// The next recorded call of a device. For the galvo and the
    /// rangefinder, none is taken past the next frame: the calls between two
    /// frames come before the second in the file.
    fn pop(&mut self, d: Device) -> Option<Item> {
        loop {
            if let Some(i) = self.queues[q(d)].pop_front() {
                return Some(i);
            }
            if d != Device::Camera && !self.queues[q(Device::Camera)].is_empty() {
                return None;
            }
            if !self.pump() {
                return None;
            }
        }
    }

    fn unpop(&mut self, d: Device, item: Item) {
        self.queues[q(d)].push_front(item);
    }

    /// Every frame's time and every `/events` message of the recording (all
    /// its parts), in order, to `on` (topic, log time ns, bytes; a frame's
    /// bytes are not given); the device calls are skipped.
    pub fn each_message(&mut self, on: &mut dyn FnMut(Topic, u64, &[u8])) {
        self.tap_events = true;
        loop {
            for queue in &mut self.queues {
                for item in queue.drain(..) {
                    if let Item::Frame { t_ns, .. } = item {
                        on(Topic::Image, t_ns, &[]);
                    }
                }
            }
            self.commands.clear();
            for (topic, t_ns, data) in self.tapped.drain(..) {
                on(topic, t_ns, &data);
            }
            if !self.pump() {
                break;
            }
        }
    }
}

/// What a replay found, for the end of `ylgs replay`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ReplayReport {
    /// Messages read.
    pub messages: u64,
    /// Device calls the replayed engine made that the recording did not
    /// have in that place (0: the engine took the recorded path exactly).
    pub desyncs: u64,
    /// The file ended early or a message was damaged.
    pub problem: Option<String>,
    /// Parts read.
    pub parts: u64,
}

/// The replay devices' shared tape.
#[derive(Clone)]
pub struct Tape {
    src: Arc<Mutex<ReplaySource>>,
    done: Arc<AtomicBool>,
    frames: Arc<AtomicU64>,
}

impl Tape {
    /// A tape over an opened source.
    pub fn new(src: ReplaySource) -> Self {
        Self {
            src: Arc::new(Mutex::new(src)),
            done: Arc::new(AtomicBool::new(false)),
            frames: Arc::new(AtomicU64::new(0)),
        }
    }

    fn lock(&self) -> Option<MutexGuard<'_, ReplaySource>> {
        self.src.lock().ok()
    }

    /// The camera asked past the last frame: the recording is played.
    pub fn finished(&self) -> bool {
        self.done.load(Ordering::Relaxed)
    }

    /// Frames replayed.
    pub fn frames(&self) -> u64 {
        self.frames.load(Ordering::Relaxed)
    }

    /// What the replay found.
    pub fn report(&self) -> ReplayReport {
        self.lock()
            .map_or_else(ReplayReport::default, |s| ReplayReport {
                messages: s.messages,
                desyncs: s.desyncs,
                problem: s.problem.clone(),
                parts: s.part + 1,
            })
    }

    /// The next JSON call of a device, parsed; a call of another kind is
    /// put back and counted as a desync.
    fn next<T: serde::de::DeserializeOwned>(
        &self,
        d: Device,
        wanted: impl Fn(&T) -> bool,
    ) -> Option<T> {
        let mut s = self.lock()?;
        let Some(item) = s.pop(d) else {
            // Mid-recording (a frame waits), the recording made no such call
            // here — unless the window's replay holds that frame back.
            if !s.queues[q(Device::Camera)].is_empty() && !s.held {
                s.desyncs += 1;
            }
            return None;
        };
        let parsed = match &item {
            Item::Json(b) => serde_json::from_slice::<T>(b).ok().filter(|v| wanted(v)),
            Item::Frame { .. } => None,
        };
        if parsed.is_none() {
            s.unpop(d, item);
            s.desyncs += 1;
        }
        parsed
    }

    /// The commands recorded before the next frame, as JSON, in order: the
    /// engine handles them at the start of the loop that takes that frame,
    /// as it did live. Reads ahead to that frame (no further).
    pub fn commands_before_next_frame(&self) -> Vec<Vec<u8>> {
        let Some(mut s) = self.lock() else {
            return Vec::new();
        };
        while s.queues[q(Device::Camera)].is_empty() {
            if !s.pump() {
                break;
            }
        }
        s.commands.drain(..).collect()
    }

    /// The three replay devices.
    pub fn devices(
        &self,
        facts: &DeviceFacts,
        pace: bool,
    ) -> (ReplayCamera, ReplayGalvo, ReplayRangefinder) {
        self.devices_with(facts, pace, None)
    }

    /// The three replay devices, the camera obeying the window's play
    /// control when one is given (instead of `pace`).
    pub fn devices_with(
        &self,
        facts: &DeviceFacts,
        pace: bool,
        control: Option<PlayFeed>,
    ) -> (ReplayCamera, ReplayGalvo, ReplayRangefinder) {
        (
            ReplayCamera {
                tape: self.clone(),
                facts: facts.clone(),
                pace: (pace && control.is_none()).then_some(None),
                control,
            },
            ReplayGalvo {
                tape: self.clone(),
                facts: facts.clone(),
                last: Mutex::new(None),
            },
            ReplayRangefinder {
                tape: self.clone(),
                name: facts.rangefinder.clone(),
                last: None,
            },
        )
    }
}

/// The recorded camera: frames decoded from the recorded JPEG bytes (the
/// same bytes the engine's frames were decoded from), at their recorded
/// times; paced on the wall clock unless the replay runs fast.
pub struct ReplayCamera {
    tape: Tape,
    facts: DeviceFacts,
    /// `Some`: paced, from (wall start, first frame time).
    pace: Option<Option<(Instant, u64)>>,
    /// The window's play control, if the window plays it.
    control: Option<PlayFeed>,
}

impl ReplayCamera {
    /// Waits (at most `timeout`) until the play control lets the frame
    /// recorded at `t_ns` go; false: not yet (paused, or not due).
    fn let_go(&self, t_ns: u64, timeout: Duration) -> bool {
        let Some(c) = &self.control else {
            return true;
        };
        let end = Instant::now() + timeout;
        loop {
            let now = Instant::now();
            let until = match c.go(t_ns) {
                Go::Now => return true,
                Go::At(due) if due <= now => return true,
                Go::At(due) => due.min(end),
                Go::Wait => end,
            };
            if now >= end {
                return false;
            }
            c.wait(until.saturating_duration_since(now));
        }
    }

    fn hold(&self, held: bool) {
        if let Some(mut s) = self.tape.lock() {
            s.held = held;
        }
    }

    fn wait_until(&mut self, t_ns: u64) {
        if let Some(p) = &mut self.pace {
            let (start, t0) = *p.get_or_insert((Instant::now(), t_ns));
            let due = start + Duration::from_nanos(t_ns.saturating_sub(t0));
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
    }
}

impl Camera for ReplayCamera {
    fn name(&self) -> &str {
        &self.facts.camera
    }

    fn resolution(&self) -> (u32, u32) {
        (self.facts.resolution[0], self.facts.resolution[1])
    }

    fn next_frame(&mut self, timeout: Duration) -> Result<Frame, DeviceError> {
        loop {
            let item = self.tape.lock().and_then(|mut s| {
                let item = s.pop(Device::Camera);
                if matches!(item, Some(Item::Frame { .. })) {
                    // Calls recorded before this frame that the replay did not make.
                    let left: usize = [Device::Galvo, Device::Rangefinder]
                        .iter()
                        .map(|d| std::mem::take(&mut s.queues[q(*d)]).len())
                        .sum();
                    s.desyncs += left as u64;
                }
                item
            });
            match item {
                Some(Item::Frame { seq, t_ns, jpeg }) => {
                    if !self.let_go(t_ns, timeout) {
                        self.hold(true);
                        if let Some(mut s) = self.tape.lock() {
                            s.unpop(Device::Camera, Item::Frame { seq, t_ns, jpeg });
                        }
                        return Err(DeviceError::Timeout {
                            device: self.facts.camera.clone(),
                            timeout,
                        });
                    }
                    self.hold(false);
                    let image = crate::vision::composite::decode_jpeg(&jpeg).map_err(|e| {
                        DeviceError::Failed {
                            device: self.facts.camera.clone(),
                            message: format!(
                                "recorded frame {seq} does not decode: {e}",
                                e = crate::util::Chain(&e)
                            ),
                        }
                    })?;
                    self.wait_until(t_ns);
                    self.tape.frames.fetch_add(1, Ordering::Relaxed);
                    if let Some(c) = &self.control {
                        c.shown(t_ns);
                    }
                    return Ok(Frame {
                        seq,
                        timestamp: Duration::from_nanos(t_ns),
                        image: Arc::new(image),
                        jpeg: Some(Arc::from(jpeg)),
                        exposed_at: None,
                    });
                }
                Some(Item::Json(b)) => {
                    if let Ok(CameraCall::NextFrame { error }) = serde_json::from_slice(&b) {
                        return Err(error.to_error());
                    }
                }
                None => {
                    self.tape.done.store(true, Ordering::Relaxed);
                    if let Some(c) = &self.control {
                        c.set_finished();
                    }
                    std::thread::sleep(timeout.min(Duration::from_millis(20)));
                    return Err(DeviceError::Timeout {
                        device: self.facts.camera.clone(),
                        timeout,
                    });
                }
            }
        }
    }

    fn exposure(&self) -> Duration {
        Duration::from_nanos(self.facts.exposure_ns)
    }

    fn set_exposure(&mut self, exposure: Duration) -> Result<(), DeviceError> {
        self.facts.exposure_ns = super::tape::ns(exposure);
        Ok(())
    }

    fn gain_db(&self) -> f64 {
        self.facts.gain_db
    }

    fn set_gain_db(&mut self, gain_db: f64) -> Result<(), DeviceError> {
        self.facts.gain_db = gain_db;
        Ok(())
    }
}

/// The recorded galvo: each command answered as it was, each state read
/// given back as it was read.
pub struct ReplayGalvo {
    tape: Tape,
    facts: DeviceFacts,
    last: Mutex<Option<StateRec>>,
}

impl ReplayGalvo {
    fn state_call(&mut self, latest: bool) -> Result<GalvoState, DeviceError> {
        let got = self.tape.next::<GalvoCall>(Device::Galvo, |c| match c {
            GalvoCall::LatestState { .. } => latest,
            GalvoCall::State { .. } => !latest,
            _ => false,
        });
        let result = match got {
            Some(GalvoCall::LatestState { result } | GalvoCall::State { result }) => result,
            _ => {
                let last = self.last.lock().ok().and_then(|l| *l);
                return Ok(last.map_or(
                    GalvoState {
                        commanded: GalvoCodes::CENTER,
                        position_codes: [32768.0; 2],
                        settled: true,
                    },
                    |s| s.to_state(),
                ));
            }
        };
        match result {
            Ok(s) => {
                if let Ok(mut l) = self.last.lock() {
                    *l = Some(s);
                }
                Ok(s.to_state())
            }
            Err(e) => Err(e.to_error()),
        }
    }
}

impl Galvo for ReplayGalvo {
    fn name(&self) -> &str {
        &self.facts.galvo
    }

    fn limits(&self) -> GalvoLimits {
        self.facts.limits()
    }

    fn command(&mut self, codes: GalvoCodes) -> Result<(), DeviceError> {
        let got = self.tape.next::<GalvoCall>(
            Device::Galvo,
            |c| matches!(c, GalvoCall::Command { codes: k, .. } if *k == [codes.x, codes.y]),
        );
        match got {
            Some(GalvoCall::Command { error: Some(e), .. }) => Err(e.to_error()),
            _ => Ok(()),
        }
    }

    fn state(&mut self) -> Result<GalvoState, DeviceError> {
        self.state_call(false)
    }

    fn latest_state(&mut self) -> Result<GalvoState, DeviceError> {
        self.state_call(true)
    }

    fn current_fault(&self) -> Option<DeviceError> {
        match self.tape.next::<GalvoCall>(Device::Galvo, |c| {
            matches!(c, GalvoCall::CurrentFault { .. })
        }) {
            Some(GalvoCall::CurrentFault { error }) => error.map(|e| e.to_error()),
            _ => None,
        }
    }
}

/// The recorded rangefinder: each call answered as it was.
pub struct ReplayRangefinder {
    tape: Tape,
    name: String,
    last: Option<RangeReading>,
}

impl ReplayRangefinder {
    fn reading(
        &mut self,
        r: Result<ReadingRec, super::tape::ErrorRec>,
    ) -> Result<RangeReading, DeviceError> {
        let r = r.map(|x| x.to_reading()).map_err(|e| e.to_error());
        if let Ok(x) = &r {
            self.last = Some(*x);
        }
        r
    }

    fn missing(&self) -> DeviceError {
        DeviceError::Failed {
            device: self.name.clone(),
            message: "the recording has no reading here".into(),
        }
    }
}

impl Rangefinder for ReplayRangefinder {
    fn name(&self) -> &str {
        &self.name
    }

    fn single_shot(&mut self, _timeout: Duration) -> Result<RangeReading, DeviceError> {
        match self.tape.next::<RangeCall>(Device::Rangefinder, |c| {
            matches!(c, RangeCall::SingleShot { .. })
        }) {
            Some(RangeCall::SingleShot { result }) => self.reading(result),
            _ => Err(self.missing()),
        }
    }

    fn set_continuous(&mut self, _on: bool) -> Result<(), DeviceError> {
        match self.tape.next::<RangeCall>(Device::Rangefinder, |c| {
            matches!(c, RangeCall::SetContinuous { .. })
        }) {
            Some(RangeCall::SetContinuous { error: Some(e), .. }) => Err(e.to_error()),
            _ => Ok(()),
        }
    }

    fn next_reading(&mut self, _timeout: Duration) -> Result<RangeReading, DeviceError> {
        match self.tape.next::<RangeCall>(Device::Rangefinder, |c| {
            matches!(c, RangeCall::NextReading { .. })
        }) {
            Some(RangeCall::NextReading { result }) => self.reading(result),
            _ => Err(self.missing()),
        }
    }

    fn burst(
        &mut self,
        shots: usize,
        _timeout: Duration,
    ) -> Option<Result<Vec<RangeReading>, DeviceError>> {
        let got = self.tape.next::<RangeCall>(
            Device::Rangefinder,
            |c| matches!(c, RangeCall::Burst { shots: n, .. } if *n == shots),
        );
        let Some(RangeCall::Burst { result, .. }) = got else {
            return Some(Err(self.missing()));
        };
        let r = result?;
        Some(match r {
            Ok(v) => {
                let v: Vec<RangeReading> = v.iter().map(ReadingRec::to_reading).collect();
                if let Some(x) = v.last() {
                    self.last = Some(*x);
                }
                Ok(v)
            }
            Err(e) => Err(e.to_error()),
        })
    }

    fn cancel_burst(&mut self) {
        self.tape
            .next::<RangeCall>(Device::Rangefinder, |c| matches!(c, RangeCall::CancelBurst));
    }

    fn latest_reading(&self) -> Option<RangeReading> {
        self.last
    }

    fn current_fault(&self) -> Option<DeviceError> {
        match self.tape.next::<RangeCall>(Device::Rangefinder, |c| {
            matches!(c, RangeCall::CurrentFault { .. })
        }) {
            Some(RangeCall::CurrentFault { error }) => error.map(|e| e.to_error()),
            _ => None,
        }
    }
}
/// Reads a recording (all its parts) by streaming: each frame's time, the
/// welds and the alarms raised.
pub fn scan(file: &Path) -> Result<Timeline, RecordError> {
    let (mut src, _) = ReplaySource::open(file)?;
    let mut t = Timeline::default();
    src.each_message(&mut |topic, t_ns, data| match topic {
        Topic::Image => t.frames_ns.push(t_ns),
        Topic::Events => {
            let Ok(v) = serde_json::from_slice::<serde_json::Value>(data) else {
                return;
            };
            let text = |k: &str| v.get(k).and_then(|x| x.as_str()).unwrap_or("").to_owned();
            let at_s = t_ns as f64 / 1e9;
            match v.get("event").and_then(|e| e.as_str()) {
                Some("weld_recorded") => t.marks.push(Mark {
                    at_s: v.get("at_s").and_then(|x| x.as_f64()).unwrap_or(at_s),
                    weld: true,
                    label: text("hole"),
                }),
                Some("alarm") if text("change") == "raised" => t.marks.push(Mark {
                    at_s,
                    weld: false,
                    label: text("message"),
                }),
                _ => {}
            }
        }
        _ => {}
    });
    Ok(t)
}

/// Reads a replay's timeline on the `ylgs-replay-scan` thread (the window
/// shows the marks once it is read).
pub fn scan_in_background(feed: &PlayFeed) -> Result<(), RecordError> {
    let (file, slot) = feed.timeline_slot();
    std::thread::Builder::new()
        .name("ylgs-replay-scan".into())
        .spawn(move || match scan(&file) {
            Ok(t) => slot.store(Some(std::sync::Arc::new(t))),
            Err(e) => tracing::warn!("{e}", e = crate::util::Chain(&e)),
        })
        .map(|_| ())
        .map_err(|e| RecordError::Thread(crate::util::chain(&e)))
}
