//! TensorBoard event files of a run, in `tb/` of its directory: every value `train.csv` and
//! `eval.csv` hold, tagged `train/<column>` and `eval/<column>` at the row's step, so that
//! `tensorboard --logdir runs/` shows each run's curves beside the others'.
//!
//! The format is TensorFlow's event file: a sequence of TFRecords (the data's length as a
//! little-endian `u64`, the masked CRC32C of those 8 bytes, the data, the masked CRC32C of the
//! data), each holding one `Event` protobuf. The first event names the file version; after it,
//! each CSV row is one event whose `Summary` holds one `simple_value` (f32) per cell. The
//! messages are declared here with the fields and numbers of TensorBoard's `event.proto` and
//! `summary.proto` that peerrl writes, so nothing needs protoc. Each event is flushed as it is
//! written, as the CSV rows are, so a killed run leaves a file that reads up to its last whole
//! record.
//!
//! Resuming a run cuts its CSVs back to the step it resumes from; its event file is then written
//! anew from the rows kept, each with the wall time the old file gave it, and replaces the old
//! one under its name (through a temporary file whose name TensorBoard does not read). So any
//! reader sees exactly the CSVs' values, each step once, without relying on TensorBoard's purge
//! of the steps after a `SessionLog` restart, which only some of its readers do.

use std::collections::HashMap;
use std::fs::{self, File, OpenOptions};
use std::io::{BufWriter, ErrorKind, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use prost::{Message, Oneof};

use super::RunError;

/// The folder of a run directory that holds its event files.
pub const TB_DIR: &str = "tb";

/// The start of every event file's name, as TensorBoard looks for them.
const EVENT_FILE_PREFIX: &str = "events.out.tfevents.";

/// Where a rewritten event file is put together; TensorBoard reads only names holding
/// `tfevents`, so a rewrite cut short is never read as part of the run.
const REWRITE_FILE: &str = "rewrite.tmp";

/// The version the first event of a file names: events carry `Summary` protos.
const FILE_VERSION: &str = "brain.Event:2";

/// `tensorboard.Event` (event.proto): the fields peerrl writes.
#[derive(Clone, PartialEq, Message)]
struct Event {
    /// Seconds since the Unix epoch.
    #[prost(double, tag = "1")]
    wall_time: f64,
    /// The training step.
    #[prost(int64, tag = "2")]
    step: i64,
    /// What the event records.
    #[prost(oneof = "What", tags = "3, 5")]
    what: Option<What>,
}

/// The `what` oneof of `tensorboard.Event`.
#[derive(Clone, PartialEq, Oneof)]
enum What {
    /// The file's format version, in its first event.
    #[prost(string, tag = "3")]
    FileVersion(String),
    /// The values of one step.
    #[prost(message, tag = "5")]
    Summary(Summary),
}

/// `tensorboard.Summary` (summary.proto).
#[derive(Clone, PartialEq, Message)]
struct Summary {
    /// One value per tag.
    #[prost(message, repeated, tag = "1")]
    value: Vec<SummaryValue>,
}

/// `tensorboard.Summary.Value`: the fields peerrl writes.
#[derive(Clone, PartialEq, Message)]
struct SummaryValue {
    /// The series' name, e.g. `train/critic_loss`.
    #[prost(string, tag = "1")]
    tag: String,
    /// The value; a oneof in the proto, so that a value of 0 is written rather than omitted.
    #[prost(oneof = "ValueKind", tags = "2")]
    value: Option<ValueKind>,
}

/// The `value` oneof of `tensorboard.Summary.Value`.
#[derive(Clone, PartialEq, Oneof)]
enum ValueKind {
    /// A scalar.
    #[prost(float, tag = "2")]
    SimpleValue(f32),
}

/// One row of a metric log as TensorBoard records it: its step and its other cells, in column
/// order.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct StepValues {
    /// The row's step (its first column).
    pub step: u64,
    /// The row's other cells that hold a value.
    pub values: Vec<(String, f64)>,
}

/// A run's event file, open for appending.
pub(super) struct EventFile {
    path: PathBuf,
    writer: BufWriter<File>,
}

impl EventFile {
    /// Starts a new event file in `tb_dir` (made if missing), removing the event files a run
    /// started earlier in the same directory left there.
    pub(super) fn create(tb_dir: &Path) -> Result<Self, RunError> {
        fs::create_dir_all(tb_dir).map_err(|e| RunError::io(tb_dir, e))?;
        for old in event_files(tb_dir)? {
            fs::remove_file(&old).map_err(|e| RunError::io(&old, e))?;
        }
        let path = tb_dir.join(new_file_name());
        let file = File::create(&path).map_err(|e| RunError::io(&path, e))?;
        let mut events = Self {
            path,
            writer: BufWriter::new(file),
        };
        events.append(&file_version_event(now()))?;
        Ok(events)
    }

    /// Writes the event file of `tb_dir` anew holding `rows`, each `(kind, row)` tagged
    /// `kind/<column>`, and opens it for appending. Rows keep the wall times the old file gave
    /// them (rows it lacks get the present time); the new file replaces the old one under its
    /// name, and any other event file there is removed.
    pub(super) fn rewrite(tb_dir: &Path, rows: &[(&str, StepValues)]) -> Result<Self, RunError> {
        fs::create_dir_all(tb_dir).map_err(|e| RunError::io(tb_dir, e))?;
        let old_files = event_files(tb_dir)?;
        let written = WallTimes::read(&old_files);
        let now = now();
        let mut bytes =
            frame_record(&file_version_event(written.file_start.unwrap_or(now)).encode_to_vec());
        for (kind, row) in rows {
            let wall_time = written.row(kind, row.step).unwrap_or(now);
            bytes.extend(frame_record(
                &scalars_event(wall_time, kind, row).encode_to_vec(),
            ));
        }
        let path = old_files
            .first()
            .cloned()
            .unwrap_or_else(|| tb_dir.join(new_file_name()));
        super::checkpoint::write_atomically_through(&tb_dir.join(REWRITE_FILE), &path, &bytes)?;
        for other in old_files.iter().filter(|f| **f != path) {
            fs::remove_file(other).map_err(|e| RunError::io(other, e))?;
        }
        let file = OpenOptions::new()
            .append(true)
            .open(&path)
            .map_err(|e| RunError::io(&path, e))?;
        Ok(Self {
            path,
            writer: BufWriter::new(file),
        })
    }

    /// Appends one row, tagged `kind/<column>`, and flushes it.
    pub(super) fn write(&mut self, kind: &str, row: &StepValues) -> Result<(), RunError> {
        self.append(&scalars_event(now(), kind, row))
    }

    fn append(&mut self, event: &Event) -> Result<(), RunError> {
        let record = frame_record(&event.encode_to_vec());
        self.writer
            .write_all(&record)
            .and_then(|()| self.writer.flush())
            .map_err(|e| RunError::io(&self.path, e))
    }
}

/// The first event of a file.
fn file_version_event(wall_time: f64) -> Event {
    Event {
        wall_time,
        step: 0,
        what: Some(What::FileVersion(FILE_VERSION.to_string())),
    }
}

/// The event of one row: each value as an f32 scalar tagged `kind/<column>`.
fn scalars_event(wall_time: f64, kind: &str, row: &StepValues) -> Event {
    let value = row
        .values
        .iter()
        .map(|(column, value)| SummaryValue {
            tag: format!("{kind}/{column}"),
            value: Some(ValueKind::SimpleValue(*value as f32)),
        })
        .collect();
    Event {
        wall_time,
        step: i64::try_from(row.step).unwrap_or(i64::MAX),
        what: Some(What::Summary(Summary { value })),
    }
}

/// The wall times an old event file gave its rows, to keep them in a rewritten one.
struct WallTimes {
    /// The wall time of the file's first event.
    file_start: Option<f64>,
    /// By kind (the tags' first part) and step.
    rows: HashMap<(String, i64), f64>,
}

impl WallTimes {
    /// The wall times in `files`; a file that cannot be read gives none.
    fn read(files: &[PathBuf]) -> Self {
        let mut times = Self {
            file_start: None,
            rows: HashMap::new(),
        };
        for file in files {
            let bytes = fs::read(file).unwrap_or_default();
            for event in read_events(&bytes) {
                match &event.what {
                    Some(What::FileVersion(_)) => {
                        times.file_start.get_or_insert(event.wall_time);
                    }
                    Some(What::Summary(summary)) => {
                        if let Some(kind) =
                            summary.value.first().and_then(|v| v.tag.split('/').next())
                        {
                            times
                                .rows
                                .insert((kind.to_string(), event.step), event.wall_time);
                        }
                    }
                    None => {}
                }
            }
        }
        times
    }

    fn row(&self, kind: &str, step: u64) -> Option<f64> {
        let step = i64::try_from(step).ok()?;
        self.rows.get(&(kind.to_string(), step)).copied()
    }
}

/// The event files in `tb_dir`, sorted by name; none when it does not exist.
fn event_files(tb_dir: &Path) -> Result<Vec<PathBuf>, RunError> {
    let entries = match fs::read_dir(tb_dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(RunError::io(tb_dir, e)),
    };
    let mut files = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| RunError::io(tb_dir, e))?;
        if entry
            .file_name()
            .to_string_lossy()
            .starts_with(EVENT_FILE_PREFIX)
        {
            files.push(entry.path());
        }
    }
    files.sort();
    Ok(files)
}

/// A new event file's name, `events.out.tfevents.<seconds>.<host>` as TensorFlow names them.
fn new_file_name() -> String {
    let seconds = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let host = super::run_dir::host_name();
    let host = if host.is_empty() { "localhost" } else { &host };
    format!("{EVENT_FILE_PREFIX}{seconds}.{host}")
}

/// The present time in seconds since the Unix epoch.
fn now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The CRC32C of `bytes`, masked as TFRecord stores it (rotated right by 15 bits, plus a
/// constant), so that a CRC of data holding CRCs is not a CRC of CRCs.
fn masked_crc32c(bytes: &[u8]) -> u32 {
    crc32c::crc32c(bytes)
        .rotate_right(15)
        .wrapping_add(0xa282_ead8)
}

/// `data` as one TFRecord.
fn frame_record(data: &[u8]) -> Vec<u8> {
    let length = (data.len() as u64).to_le_bytes();
    let mut record = Vec::with_capacity(data.len() + 16);
    record.extend_from_slice(&length);
    record.extend_from_slice(&masked_crc32c(&length).to_le_bytes());
    record.extend_from_slice(data);
    record.extend_from_slice(&masked_crc32c(data).to_le_bytes());
    record
}

/// The data of the TFRecords in `bytes`, up to the first one cut short or failing a checksum
/// (the record a kill interrupted).
fn read_records(mut bytes: &[u8]) -> Vec<&[u8]> {
    let mut records = Vec::new();
    while let Some((length, rest)) = bytes.split_first_chunk::<8>() {
        let Some((length_crc, rest)) = rest.split_first_chunk::<4>() else {
            break;
        };
        if u32::from_le_bytes(*length_crc) != masked_crc32c(length) {
            break;
        }
        let Ok(size) = usize::try_from(u64::from_le_bytes(*length)) else {
            break;
        };
        if rest.len() < size.saturating_add(4) {
            break;
        }
        let (data, rest) = rest.split_at(size);
        let (data_crc, rest) = rest.split_at(4);
        if data_crc != masked_crc32c(data).to_le_bytes() {
            break;
        }
        records.push(data);
        bytes = rest;
    }
    records
}

/// The events of an event file's bytes, up to the first record that is cut short or does not
/// decode.
fn read_events(bytes: &[u8]) -> Vec<Event> {
    read_records(bytes)
        .into_iter()
        .map_while(|data| Event::decode(data).ok())
        .collect()
}

/// Reading a run's event files back, for the tests that compare them with its CSVs.
#[cfg(test)]
pub(crate) mod testing {
    use super::*;

    /// One scalar as TensorBoard reads it.
    #[derive(Clone, Debug)]
    pub(crate) struct Scalar {
        pub tag: String,
        pub step: i64,
        pub value: f32,
    }

    /// Equal values, NaN equal to NaN (an online run's episode return before its first
    /// episode ends).
    impl PartialEq for Scalar {
        fn eq(&self, other: &Self) -> bool {
            let same_value =
                self.value == other.value || (self.value.is_nan() && other.value.is_nan());
            self.tag == other.tag && self.step == other.step && same_value
        }
    }

    /// Asserts that the event files of `run_dir` hold exactly the values of its CSVs: each
    /// cell once, at its row's step, as an f32.
    pub(crate) fn assert_tensorboard_holds_the_csvs(run_dir: &Path) {
        let by_tag_and_step = |mut scalars: Vec<Scalar>| {
            scalars.sort_by_key(|s| (s.tag.clone(), s.step));
            scalars
        };
        let read = by_tag_and_step(read_scalars(run_dir));
        assert!(!read.is_empty(), "{}: no scalars", run_dir.display());
        assert_eq!(
            read,
            by_tag_and_step(csv_scalars(run_dir)),
            "{}",
            run_dir.display()
        );
    }

    /// Every scalar in the event files of `run_dir`, in file order.
    pub(crate) fn read_scalars(run_dir: &Path) -> Vec<Scalar> {
        let mut scalars = Vec::new();
        for file in event_files(&run_dir.join(TB_DIR)).expect("tb/ lists") {
            let bytes = fs::read(&file).expect("reads");
            for event in read_events(&bytes) {
                let Some(What::Summary(summary)) = event.what else {
                    continue;
                };
                for value in summary.value {
                    let Some(ValueKind::SimpleValue(simple)) = value.value else {
                        panic!("{}: no simple_value", value.tag);
                    };
                    scalars.push(Scalar {
                        tag: value.tag,
                        step: event.step,
                        value: simple,
                    });
                }
            }
        }
        scalars
    }

    /// The scalars that `train.csv` and `eval.csv` of `run_dir` hold, as TensorBoard should.
    fn csv_scalars(run_dir: &Path) -> Vec<Scalar> {
        let mut scalars = Vec::new();
        for kind in ["train", "eval"] {
            let text = fs::read_to_string(run_dir.join(format!("{kind}.csv"))).expect("reads");
            let mut lines = text.lines();
            let columns: Vec<&str> = lines.next().expect("a header").split(',').collect();
            for line in lines {
                let cells: Vec<&str> = line.split(',').collect();
                let step: i64 = cells[0].parse().expect("a step");
                for (column, cell) in columns.iter().zip(&cells).skip(1) {
                    if !cell.is_empty() {
                        scalars.push(Scalar {
                            tag: format!("{kind}/{column}"),
                            step,
                            value: cell.parse::<f64>().expect("a number") as f32,
                        });
                    }
                }
            }
        }
        scalars
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(step: u64, values: &[(&str, f64)]) -> StepValues {
        StepValues {
            step,
            values: values.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        }
    }

    fn hex(text: &str) -> Vec<u8> {
        (0..text.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex"))
            .collect()
    }

    #[test]
    fn masked_crc32c_gives_the_known_values() {
        // The CRC-32C check value and RFC 3720's 32 zero bytes.
        assert_eq!(crc32c::crc32c(b"123456789"), 0xe306_9283);
        assert_eq!(crc32c::crc32c(&[0; 32]), 0x8a91_36aa);
        // Masked as TensorBoard's own `masked_crc32c` gives it.
        assert_eq!(masked_crc32c(b"123456789"), 0xc78a_b0e5);
    }

    #[test]
    fn records_are_byte_for_byte_those_tensorboard_writes() {
        // The same events serialised with TensorBoard's `event_pb2` and framed by its Python
        // `RecordWriter`.
        let file_version = frame_record(&file_version_event(1.5).encode_to_vec());
        assert_eq!(
            file_version,
            hex("1800000000000000a37f4b2209000000000000f83f1a0d627261696e2e4576656e743a322a28646c")
        );
        let losses = row(7, &[("critic_loss", 0.25), ("actor_loss", 0.0)]);
        let scalars = frame_record(&scalars_event(1.5, "train", &losses).encode_to_vec());
        assert_eq!(
            scalars,
            hex(concat!(
                "40000000000000002817f49509000000000000f83f10072a330a180a11747261696e2f6372697469",
                "635f6c6f7373150000803e0a170a10747261696e2f6163746f725f6c6f73731500000000f9f53a95",
            ))
        );
    }

    #[test]
    fn records_read_back_as_written_up_to_one_cut_short() {
        let events = [
            file_version_event(10.0),
            scalars_event(11.0, "train", &row(1, &[("loss", -0.5), ("q", 3.0)])),
            scalars_event(12.0, "eval", &row(2, &[("mean_return", 0.0)])),
        ];
        let mut bytes = Vec::new();
        for event in &events {
            bytes.extend(frame_record(&event.encode_to_vec()));
        }
        assert_eq!(read_events(&bytes), events);
        assert_eq!(read_events(&bytes[..bytes.len() - 1]), events[..2]);
        let mut flipped = bytes.clone();
        let last = flipped.len() - 6;
        flipped[last] ^= 1;
        assert_eq!(read_events(&flipped), events[..2], "a failing checksum");
        assert!(read_events(&bytes[..7]).is_empty());
    }

    #[test]
    fn each_row_is_on_disk_once_written() {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut events = EventFile::create(&dir.path().join(TB_DIR)).expect("creates");
        events
            .write("train", &row(5, &[("critic_loss", 1.25)]))
            .expect("writes");
        events
            .write("eval", &row(5, &[("mean_return", 7.0)]))
            .expect("writes");
        // Read while the writer is open, as after a kill.
        let scalars = testing::read_scalars(dir.path());
        let read: Vec<(&str, i64, f32)> = scalars
            .iter()
            .map(|s| (s.tag.as_str(), s.step, s.value))
            .collect();
        assert_eq!(
            read,
            [("train/critic_loss", 5, 1.25), ("eval/mean_return", 5, 7.0)]
        );
        let files = event_files(&dir.path().join(TB_DIR)).expect("lists");
        assert_eq!(files.len(), 1);
        let name = files[0].file_name().unwrap().to_string_lossy().into_owned();
        assert!(name.starts_with(EVENT_FILE_PREFIX), "{name}");
    }

    #[test]
    fn a_rewrite_keeps_the_file_name_and_the_wall_times_of_the_rows_kept() {
        let dir = tempfile::tempdir().expect("temp dir");
        let tb = dir.path().join(TB_DIR);
        let mut events = EventFile::create(&tb).expect("creates");
        for step in [10, 20, 30] {
            events
                .write("train", &row(step, &[("loss", step as f64)]))
                .expect("writes");
        }
        drop(events);
        let [old] = event_files(&tb)
            .expect("lists")
            .try_into()
            .expect("one file");
        let old_events = read_events(&fs::read(&old).expect("reads"));

        let kept = [
            ("train", row(10, &[("loss", 10.0)])),
            ("train", row(20, &[("loss", 20.0)])),
        ];
        let mut events = EventFile::rewrite(&tb, &kept).expect("rewrites");
        events
            .write("train", &row(30, &[("loss", 31.0)]))
            .expect("writes");
        let [new] = event_files(&tb)
            .expect("lists")
            .try_into()
            .expect("one file");
        assert_eq!(new, old);
        assert!(!tb.join(REWRITE_FILE).exists());
        let new_events = read_events(&fs::read(&new).expect("reads"));
        assert_eq!(
            new_events[..3],
            old_events[..3],
            "wall times and values kept"
        );
        let values: Vec<f32> = testing::read_scalars(dir.path())
            .iter()
            .map(|s| s.value)
            .collect();
        assert_eq!(values, [10.0, 20.0, 31.0]);
    }

    #[test]
    fn a_new_event_file_replaces_those_of_a_run_started_before() {
        let dir = tempfile::tempdir().expect("temp dir");
        let tb = dir.path().join(TB_DIR);
        fs::create_dir(&tb).expect("mkdir");
        fs::write(tb.join("events.out.tfevents.1.old"), b"old").expect("writes");
        let mut events = EventFile::create(&tb).expect("creates");
        events
            .write("train", &row(1, &[("loss", 2.0)]))
            .expect("writes");
        let files = event_files(&tb).expect("lists");
        assert_eq!(files.len(), 1);
        assert_ne!(files[0], tb.join("events.out.tfevents.1.old"));
        assert_eq!(testing::read_scalars(dir.path()).len(), 1);
    }
}
