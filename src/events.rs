//! The scripted events of a recording, as a topic: `/enmbench/events`,
//! type `std_msgs/msg/String`, one JSON object per message, logged at the
//! simulated time the event happens (nanoseconds). A score of the recording
//! then needs nothing but the bag (see `enmbench score` and the README's
//! "Events topic" section for the schema).
//!
//! Every object has `"event"` (its kind) and `"t_s"` (seconds from the start
//! of the simulation, the message's log time). Kinds:
//!
//! - `header` (at 0 s): schema version, the writing command, scenario, seed,
//!   world, route, duration and the scenario's expectations;
//! - `kidnap`: the teleport, with the true pose before and after (map frame);
//! - `lidar_blackout`: the LiDAR is off over `[start_s, end_s)`;
//! - `wheel_slip`: odometry slip variance times `factor` over `[start_s, end_s)`;
//! - `person`: a person appears at `t_s` and walks a path;
//! - `door`: a door closes at `t_s` (a wall segment not in the map).
//!
//! Readers ignore kinds they do not know, so later versions may add some.

use crate::scenario::spec::{Expectations, Scenario};
use anyhow::{Context, Result, bail};
use logio::BagReader;
use logio::msg::StringMsg;
use serde::{Deserialize, Serialize};

/// Topic of the scripted events.
pub const EVENTS_TOPIC: &str = "/enmbench/events";
/// Version of the event schema written by this build.
pub const EVENTS_VERSION: u32 = 1;
/// Longest event message accepted, bytes (a person's path of a few thousand
/// points fits easily).
pub const MAX_EVENT_BYTES: usize = 1 << 20;
/// Most events read from one recording.
pub const MAX_EVENTS: usize = 1_000_000;

/// The first event of a recording: what was simulated.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Schema version ([`EVENTS_VERSION`]).
    pub version: u32,
    /// The command that wrote the recording: `run` or `simulate`.
    pub command: String,
    /// Scenario name (`None` for `enmbench simulate`).
    pub scenario: Option<String>,
    /// Scenario description.
    #[serde(default)]
    pub description: String,
    /// World name.
    pub world: String,
    /// Route name.
    pub route: String,
    /// Seed of every random process of the run.
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
    /// Observation model of the localizer that ran in the loop (`run` only).
    #[serde(default)]
    pub observation: Option<String>,
    /// Random kidnap probability per metre travelled.
    #[serde(default)]
    pub random_kidnap_per_m: f64,
    /// The scenario's expectations (empty for `simulate`).
    #[serde(default)]
    pub expect: Expectations,
}

/// One event. Times are seconds from the start of the simulation; poses are
/// `[x m, y m, yaw rad]` of base_link in map; points `[x m, y m]` in map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum Event {
    Header {
        t_s: f64,
        #[serde(flatten)]
        header: Header,
    },
    Kidnap {
        /// Time of the teleport (the physics time it happened).
        t_s: f64,
        /// The same, nanoseconds (exact).
        t_ns: u64,
        /// The time the scenario asked for (`None` for a random kidnap by
        /// distance travelled).
        scheduled_s: Option<f64>,
        /// The target was drawn at random.
        random: bool,
        /// True pose before the teleport.
        from: [f64; 3],
        /// True pose after it.
        to: [f64; 3],
    },
    LidarBlackout {
        t_s: f64,
        start_s: f64,
        end_s: f64,
    },
    WheelSlip {
        t_s: f64,
        start_s: f64,
        end_s: f64,
        /// Multiplier of the odometry slip variance.
        factor: f64,
    },
    Person {
        /// Time the person appears at the first point of the path.
        t_s: f64,
        path: Vec<[f64; 2]>,
        /// Walking speed, m/s.
        speed_mps: f64,
        /// Body radius, metres.
        radius_m: f64,
        /// Walks the closed path forever.
        looped: bool,
        /// `world` (from the world file) or `scenario`.
        source: String,
    },
    Door {
        /// Time the door closes.
        t_s: f64,
        from: [f64; 2],
        to: [f64; 2],
    },
}

impl Event {
    /// Time of the event (its log time), seconds.
    pub fn time_s(&self) -> f64 {
        match self {
            Event::Header { t_s, .. }
            | Event::Kidnap { t_s, .. }
            | Event::LidarBlackout { t_s, .. }
            | Event::WheelSlip { t_s, .. }
            | Event::Person { t_s, .. }
            | Event::Door { t_s, .. } => *t_s,
        }
    }

    /// Log time of the event's message, nanoseconds (a kidnap's exact time).
    pub fn log_time_ns(&self) -> u64 {
        match self {
            Event::Kidnap { t_ns, .. } => *t_ns,
            other => to_ns(other.time_s()),
        }
    }

    /// The message: the event as one line of JSON.
    pub fn to_msg(&self) -> Result<StringMsg> {
        Ok(StringMsg {
            data: serde_json::to_string(self).context("encoding an event as JSON")?,
        })
    }
}

/// Nanoseconds of a time in seconds (0 for negative or NaN times).
pub fn to_ns(t_s: f64) -> u64 {
    if t_s.is_finite() && t_s > 0.0 {
        libm::round(t_s * 1e9) as u64
    } else {
        0
    }
}

/// The header of a scenario run with `seed` by a localizer with `observation`.
pub fn run_header(sc: &Scenario, seed: u64, observation: &str) -> Event {
    Event::Header {
        t_s: 0.0,
        header: Header {
            version: EVENTS_VERSION,
            command: "run".into(),
            scenario: Some(sc.name.clone()),
            description: sc.description.clone(),
            world: sc.world.name.clone(),
            route: sc.route.name.clone(),
            seed,
            duration_s: sc.duration_s,
            observation: Some(observation.to_string()),
            random_kidnap_per_m: sc.random_kidnap_per_m,
            expect: sc.expect.clone(),
        },
    }
}

/// A person as an event; `source` is `world` or `scenario`.
pub fn person(p: &sim::Person, source: &str) -> Event {
    Event::Person {
        t_s: p.start_time,
        path: p.path.iter().map(|q| [q.x, q.y]).collect(),
        speed_mps: p.speed,
        radius_m: p.radius,
        looped: p.looped,
        source: source.into(),
    }
}

/// The events a scenario scripts before it starts, in time order: people,
/// doors, blackouts and slips (kidnaps are recorded when they happen).
pub fn scripted(sc: &Scenario) -> Vec<Event> {
    let pt = |p: &sim::DVec2| [p.x, p.y];
    let mut out: Vec<Event> = Vec::new();
    out.extend(sc.static_world.people.iter().map(|p| person(p, "world")));
    out.extend(sc.people.iter().map(|p| person(p, "scenario")));
    out.extend(sc.doors.iter().map(|d| Event::Door {
        t_s: d.at_s,
        from: pt(&d.from),
        to: pt(&d.to),
    }));
    out.extend(sc.blackouts.iter().map(|&(a, b)| Event::LidarBlackout {
        t_s: a,
        start_s: a,
        end_s: b,
    }));
    out.extend(sc.slips.iter().map(|s| Event::WheelSlip {
        t_s: s.from_s,
        start_s: s.from_s,
        end_s: s.to_s,
        factor: s.factor,
    }));
    out.sort_by(|a, b| a.time_s().total_cmp(&b.time_s()));
    out
}

/// The events read from a recording.
#[derive(Clone, Debug, Default)]
pub struct Recorded {
    /// The header, if the topic held one.
    pub header: Option<Header>,
    /// Every known event in log-time order (the header included).
    pub events: Vec<Event>,
    /// Messages of unknown kinds, skipped.
    pub unknown: usize,
}

impl Recorded {
    /// Teleport times of the kidnaps, seconds (from the exact nanoseconds,
    /// as the runner computes them), in time order.
    pub fn kidnap_times(&self) -> Vec<f64> {
        self.events
            .iter()
            .filter_map(|e| match e {
                Event::Kidnap { t_ns, .. } => Some(*t_ns as f64 * 1e-9),
                _ => None,
            })
            .collect()
    }
}

/// Reads [`EVENTS_TOPIC`] of `bag`; `None` if the bag has no such topic.
/// A message that is not an event object is an error naming the file and
/// its time; an object of an unknown kind is counted and skipped.
pub fn read(bag: &BagReader) -> Result<Option<Recorded>> {
    if bag.topic(EVENTS_TOPIC).is_none() {
        return Ok(None);
    }
    let path = bag.path().display().to_string();
    let mut rec = Recorded::default();
    for (n, (t_ns, msg)) in bag
        .read_topic::<StringMsg>(EVENTS_TOPIC)?
        .into_iter()
        .enumerate()
    {
        if n >= MAX_EVENTS {
            bail!("{path}: {EVENTS_TOPIC} holds more than {MAX_EVENTS} events");
        }
        let at = format!("{path}: {EVENTS_TOPIC} at {} s", t_ns as f64 * 1e-9);
        if msg.data.len() > MAX_EVENT_BYTES {
            bail!(
                "{at}: an event of {} bytes (at most {MAX_EVENT_BYTES})",
                msg.data.len()
            );
        }
        let v: serde_json::Value =
            serde_json::from_str(&msg.data).with_context(|| format!("{at}: not JSON"))?;
        let Some(kind) = v.get("event").and_then(|k| k.as_str()) else {
            bail!("{at}: not an event (a JSON object with a string \"event\")");
        };
        let kind = kind.to_string();
        match serde_json::from_value::<Event>(v) {
            Ok(e) => {
                if let Event::Header { header, .. } = &e
                    && rec.header.is_none()
                {
                    rec.header = Some(header.clone());
                }
                rec.events.push(e);
            }
            Err(_) if !KNOWN_KINDS.contains(&kind.as_str()) => rec.unknown += 1,
            Err(e) => bail!("{at}: a `{kind}` event with bad fields: {e}"),
        }
    }
    Ok(Some(rec))
}

/// The event kinds of [`Event`].
const KNOWN_KINDS: [&str; 6] = [
    "header",
    "kidnap",
    "lidar_blackout",
    "wheel_slip",
    "person",
    "door",
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_are_flat_json_objects_that_read_back() {
        let h = Event::Header {
            t_s: 0.0,
            header: Header {
                version: EVENTS_VERSION,
                command: "run".into(),
                scenario: Some("box".into()),
                world: "box_room".into(),
                seed: 3,
                duration_s: 20.0,
                expect: Expectations {
                    recover_within_s: Some(12.0),
                    ..Default::default()
                },
                ..Default::default()
            },
        };
        let v = serde_json::to_value(&h).unwrap();
        assert_eq!(v["event"], "header");
        assert_eq!(v["scenario"], "box");
        assert_eq!(v["expect"]["recover_within_s"], 12.0);
        assert_eq!(serde_json::from_value::<Event>(v).unwrap(), h);
        let k = Event::Kidnap {
            t_s: 9.990000001,
            t_ns: 9_990_000_001,
            scheduled_s: Some(10.0),
            random: false,
            from: [1.0, 2.0, 0.5],
            to: [4.2, 2.6, 3.1],
        };
        let text = k.to_msg().unwrap().data;
        assert!(
            text.starts_with("{\"event\":\"kidnap\",\"t_s\":9.990000001"),
            "{text}"
        );
        assert_eq!(serde_json::from_str::<Event>(&text).unwrap(), k);
    }

    #[test]
    fn the_events_topic_reads_back_and_unknown_kinds_are_skipped() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("ev.mcap");
        let mut w = logio::BagWriter::create(&path).unwrap();
        let kidnap = Event::Kidnap {
            t_s: 5.0,
            t_ns: 5_000_000_000,
            scheduled_s: None,
            random: true,
            from: [0.0; 3],
            to: [1.0, 1.0, 1.0],
        };
        let later = StringMsg {
            data: r#"{"event":"rain","t_s":6.0}"#.into(),
        };
        w.write(EVENTS_TOPIC, 6_000_000_000, &later).unwrap();
        w.write(EVENTS_TOPIC, 5_000_000_000, &kidnap.to_msg().unwrap())
            .unwrap();
        w.finish().unwrap();
        let bag = BagReader::open(&path).unwrap();
        let r = read(&bag).unwrap().unwrap();
        assert_eq!(r.kidnap_times(), vec![5.0]);
        assert_eq!(r.unknown, 1);
        assert!(r.header.is_none());

        let bad = dir.path().join("bad.mcap");
        let mut w = logio::BagWriter::create(&bad).unwrap();
        let msg = StringMsg {
            data: r#"{"event":"kidnap","t_s":"soon"}"#.into(),
        };
        w.write(EVENTS_TOPIC, 1, &msg).unwrap();
        w.finish().unwrap();
        let e = read(&BagReader::open(&bad).unwrap()).unwrap_err();
        let text = format!("{e:#}");
        assert!(
            text.contains("bad.mcap") && text.contains("kidnap"),
            "{text}"
        );
    }
}
