//! Reading MCAP recordings message by message, with bounded memory, up to the first damage.
//!
//! [`RecordingReader`] drives `mcap`'s sans-io [`LinearReader`] over any [`Read`] (a file, a
//! byte slice): the bytes are pulled as the reader asks for them, so memory is bounded by the
//! largest record ([`ReadOptions::max_record_bytes`]), not by the file. Chunks are decompressed
//! as they stream and their CRCs are checked. A recording whose writer was killed (no summary,
//! a chunk cut short) or whose bytes were damaged is read up to the damage: the reader then
//! stops and [`RecordingReader::damage`] says where (the byte offset, how many messages were
//! intact, the last one's topic and time) and why.

use crate::error::{CaptureError, Result};
use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::HashMap;
use std::fmt;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Limits of [`RecordingReader`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadOptions {
    /// Largest record (and decompressed chunk) accepted, bytes: a corrupt length field is
    /// refused instead of allocated.
    pub max_record_bytes: usize,
    /// Largest attachment kept in memory, bytes (larger ones are skipped).
    pub max_attachment_bytes: usize,
}

impl Default for ReadOptions {
    /// 256 MiB records, 16 MiB attachments.
    fn default() -> Self {
        ReadOptions { max_record_bytes: 256 << 20, max_attachment_bytes: 16 << 20 }
    }
}

/// The channel a message was logged on.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelInfo {
    /// Topic.
    pub topic: String,
    /// Message encoding (`protobuf`, `cdr`, `json`, ...).
    pub message_encoding: String,
    /// Schema name (`foxglove.RawImage`, `sensor_msgs/msg/Image`, ...; empty without one).
    pub schema_name: String,
    /// Schema encoding (`protobuf`, `ros2msg`, `jsonschema`, ...).
    pub schema_encoding: String,
    /// The schema itself (to copy the channel into another recording).
    pub schema_data: Vec<u8>,
}

/// One message of a recording, with its channel.
#[derive(Debug, Clone, PartialEq)]
pub struct McapMessage {
    /// The channel.
    pub channel: Arc<ChannelInfo>,
    /// Log time, ns.
    pub log_time: u64,
    /// Publish time, ns.
    pub publish_time: u64,
    /// Payload.
    pub data: Vec<u8>,
}

impl McapMessage {
    /// `topic @ log_time` for messages about this message.
    pub fn describe(&self) -> String {
        format!("{} at {} ns", self.channel.topic, self.log_time)
    }
}

/// An attachment of a recording (e.g. `rig.json`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Attachment {
    /// Name.
    pub name: String,
    /// Media type.
    pub media_type: String,
    /// Content.
    pub data: Vec<u8>,
}

/// What a reader yields, in file order.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// A message.
    Message(McapMessage),
    /// An attachment.
    Attachment(Attachment),
    /// A message or attachment that could not be used (unknown channel, oversized attachment):
    /// reported and skipped; reading goes on.
    Skipped {
        /// What and why.
        reason: String,
    },
}

/// Where and why reading stopped early.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Damage {
    /// The recording.
    pub path: PathBuf,
    /// Bytes of the file consumed when the damage was found: the damage starts at or shortly
    /// before this offset (within the record or chunk being read).
    pub offset: u64,
    /// Length of the file, if known.
    pub file_len: Option<u64>,
    /// Messages read intact before it.
    pub messages_before: u64,
    /// Topic and log time of the last intact message.
    pub last_message: Option<(String, u64)>,
    /// The reader's error.
    pub reason: String,
}

impl fmt::Display for Damage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: damaged at about byte {}", self.path.display(), self.offset)?;
        if let Some(n) = self.file_len {
            write!(f, " of {n}")?;
        }
        write!(
            f,
            " ({}); read up to there: {} intact messages",
            self.reason, self.messages_before
        )?;
        if let Some((topic, t)) = &self.last_message {
            write!(f, ", the last on {topic} at {t} ns")?;
        }
        Ok(())
    }
}

/// Counts the bytes handed to the reader.
struct Counting<R> {
    inner: R,
    fed: u64,
}

/// Streams the messages and attachments of an MCAP recording (see the module documentation).
pub struct RecordingReader<R> {
    source: Counting<R>,
    reader: LinearReader,
    path: PathBuf,
    file_len: Option<u64>,
    options: ReadOptions,
    schemas: HashMap<u16, (String, String, Vec<u8>)>,
    channels: HashMap<u16, Arc<ChannelInfo>>,
    messages: u64,
    last: Option<(String, u64)>,
    damage: Option<Damage>,
    done: bool,
    saw_data_end: bool,
}

impl<R> fmt::Debug for RecordingReader<R> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("RecordingReader")
            .field("path", &self.path)
            .field("messages", &self.messages)
            .field("damage", &self.damage)
            .finish()
    }
}

impl RecordingReader<std::io::BufReader<std::fs::File>> {
    /// Opens a recording file.
    pub fn open(path: &Path, options: ReadOptions) -> Result<Self> {
        let f = std::fs::File::open(path).map_err(|e| CaptureError::io(path, e))?;
        let len = f.metadata().ok().map(|m| m.len());
        let mut r =
            RecordingReader::new(std::io::BufReader::with_capacity(1 << 20, f), path, options);
        r.file_len = len;
        Ok(r)
    }
}

impl<R: Read> RecordingReader<R> {
    /// A reader of `source`; `name` names it in messages.
    pub fn new(source: R, name: &Path, options: ReadOptions) -> Self {
        let opts = LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_record_length_limit(options.max_record_bytes);
        RecordingReader {
            source: Counting { inner: source, fed: 0 },
            reader: LinearReader::new_with_options(opts),
            path: name.into(),
            file_len: None,
            options,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            messages: 0,
            last: None,
            damage: None,
            done: false,
            saw_data_end: false,
        }
    }

    /// Where reading stopped early, once the reader has returned `None` (`None`: the recording
    /// was read to its end).
    pub fn damage(&self) -> Option<&Damage> {
        self.damage.as_ref()
    }

    /// Messages read so far.
    pub fn messages_read(&self) -> u64 {
        self.messages
    }

    /// Whether the recording ended properly (data end record seen, nothing damaged).
    pub fn complete(&self) -> bool {
        self.done && self.damage.is_none() && self.saw_data_end
    }

    fn fail(&mut self, reason: String) {
        self.done = true;
        self.damage = Some(Damage {
            path: self.path.clone(),
            offset: self.source.fed,
            file_len: self.file_len,
            messages_before: self.messages,
            last_message: self.last.clone(),
            reason,
        });
    }

    /// A record the linear reader yielded: update the channel tables or make an item.
    fn record(&mut self, opcode: u8, data: &[u8]) -> std::result::Result<Option<Item>, String> {
        if !is_used(opcode) {
            return Ok(None);
        }
        check_string_lengths(opcode, data)?;
        let rec = mcap::parse_record(opcode, data)
            .map_err(|e| format!("a corrupt record (opcode {opcode:#04x}): {e}"))?;
        Ok(match rec {
            Record::Schema { header, data } => {
                self.schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
                None
            }
            Record::Channel(c) => {
                let (schema_name, schema_encoding, schema_data) =
                    self.schemas.get(&c.schema_id).cloned().unwrap_or_default();
                let info = ChannelInfo {
                    topic: c.topic,
                    message_encoding: c.message_encoding,
                    schema_name,
                    schema_encoding,
                    schema_data,
                };
                self.channels.insert(c.id, Arc::new(info));
                None
            }
            Record::Message { header, data } => match self.channels.get(&header.channel_id) {
                Some(ch) => {
                    self.messages += 1;
                    self.last = Some((ch.topic.clone(), header.log_time));
                    Some(Item::Message(McapMessage {
                        channel: ch.clone(),
                        log_time: header.log_time,
                        publish_time: header.publish_time,
                        data: data.into_owned(),
                    }))
                }
                None => Some(Item::Skipped {
                    reason: format!(
                        "a message at {} ns on channel {} that was never declared",
                        header.log_time, header.channel_id
                    ),
                }),
            },
            Record::Attachment { header, data, .. } => {
                if data.len() > self.options.max_attachment_bytes {
                    Some(Item::Skipped {
                        reason: format!(
                            "attachment {:?} of {} bytes is above the {} byte limit",
                            header.name,
                            data.len(),
                            self.options.max_attachment_bytes
                        ),
                    })
                } else {
                    Some(Item::Attachment(Attachment {
                        name: header.name,
                        media_type: header.media_type,
                        data: data.into_owned(),
                    }))
                }
            }
            Record::DataEnd(_) => {
                self.saw_data_end = true;
                None
            }
            _ => None,
        })
    }
}

/// The string and map length fields of schema, channel and attachment records are checked
/// against the record's size before the record is parsed: `mcap`'s parser reserves a string's
/// claimed length before reading it, so a corrupt length must not get that far.
fn check_string_lengths(opcode: u8, data: &[u8]) -> std::result::Result<(), String> {
    let too_long = || {
        format!(
            "a corrupt record (opcode {opcode:#04x}): a length field runs past the record's {} bytes",
            data.len()
        )
    };
    let u32_at = |o: usize| {
        data.get(o..o + 4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
            .ok_or_else(too_long)
    };
    // Skips a u32-length-prefixed field at `o` that must end by `end`; returns its end.
    let field = |o: usize, end: usize| -> std::result::Result<usize, String> {
        let n = u32_at(o)?;
        o.checked_add(4).and_then(|b| b.checked_add(n)).filter(|&e| e <= end).ok_or_else(too_long)
    };
    let end = data.len();
    match opcode {
        // Schema: id u16, name, encoding (the data length is checked by the parser).
        0x03 => {
            let o = field(2, end)?;
            field(o, end)?;
        }
        // Channel: id u16, schema_id u16, topic, message_encoding, metadata (byte length, then
        // key/value string pairs).
        0x04 => {
            let o = field(field(4, end)?, end)?;
            let map_end = field(o, end)?;
            let mut k = o + 4;
            while k < map_end {
                k = field(field(k, map_end)?, map_end)?;
            }
        }
        // Attachment: log_time, create_time, name, media_type.
        0x09 => {
            let o = field(16, end)?;
            field(o, end)?;
        }
        _ => {}
    }
    Ok(())
}

/// Records the reader uses; every other record (indexes, statistics, metadata, the summary) is
/// skipped unparsed.
fn is_used(opcode: u8) -> bool {
    matches!(opcode, 0x03 | 0x04 | 0x05 | 0x09 | 0x0F)
}

impl<R: Read> Iterator for RecordingReader<R> {
    type Item = Item;

    fn next(&mut self) -> Option<Item> {
        if self.done {
            return None;
        }
        loop {
            // `mcap` 0.26's reader panics on some malformed chunks (an uncompressed chunk whose
            // record runs past the chunk's end: "attempt to subtract with overflow" in
            // linear_reader.rs, found by our fuzzer; release builds wrap instead). Such a panic
            // is the damage of this recording: reading stops there and says so.
            let reader = &mut self.reader;
            let event = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(move || {
                let r = reader;
                r.next_event()
            })) {
                Ok(None) => {
                    self.done = true;
                    return None;
                }
                Ok(Some(e)) => e,
                Err(_) => {
                    self.fail("a malformed chunk (a record runs past the end of its chunk)".into());
                    return None;
                }
            };
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let buf = self.reader.insert(need);
                    let n = loop {
                        match self.source.inner.read(buf) {
                            Ok(n) => break n,
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            Err(e) => {
                                self.fail(format!("read error: {e}"));
                                return None;
                            }
                        }
                    };
                    self.source.fed += n as u64;
                    self.reader.notify_read(n);
                }
                Ok(LinearReadEvent::Record { opcode, data }) => {
                    let data = data.to_vec();
                    match self.record(opcode, &data) {
                        Ok(Some(item)) => return Some(item),
                        Ok(None) => {}
                        Err(reason) => {
                            self.fail(reason);
                            return None;
                        }
                    }
                }
                Err(e) => {
                    let reason = match e {
                        mcap::McapError::UnexpectedEof => "the file ends inside a record: the writer was stopped before it finished".to_string(),
                        other => other.to_string(),
                    };
                    self.fail(reason);
                    return None;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::io::Cursor;

    /// A small chunked, zstd-compressed recording: `n` messages on two channels, an attachment.
    pub(crate) fn sample(n: u64, chunk: u64) -> Vec<u8> {
        let mut out = Cursor::new(Vec::new());
        {
            let opts = mcap::WriteOptions::new()
                .compression(Some(mcap::Compression::Zstd))
                .chunk_size(Some(chunk));
            let mut w = mcap::Writer::with_options(&mut out, opts).unwrap();
            let s = w.add_schema("test.Thing", "jsonschema", b"{}").unwrap();
            let a = w.add_channel(s, "/a", "json", &BTreeMap::new()).unwrap();
            let b = w.add_channel(s, "/b", "json", &BTreeMap::new()).unwrap();
            w.attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: "rig.json".into(),
                media_type: "application/json".into(),
                data: b"{}".as_slice().into(),
            })
            .unwrap();
            for i in 0..n {
                let ch = if i % 2 == 0 { a } else { b };
                let payload = format!("{{\"i\":{i},\"pad\":\"{}\"}}", "x".repeat(200));
                w.write_to_known_channel(
                    &mcap::records::MessageHeader {
                        channel_id: ch,
                        sequence: i as u32,
                        log_time: 1000 + i,
                        publish_time: 1000 + i,
                    },
                    payload.as_bytes(),
                )
                .unwrap();
            }
            w.finish().unwrap();
        }
        out.into_inner()
    }

    fn read_all(bytes: &[u8]) -> (Vec<Item>, Option<Damage>, bool) {
        let mut r =
            RecordingReader::new(Cursor::new(bytes), Path::new("t.mcap"), ReadOptions::default());
        let items: Vec<Item> = r.by_ref().collect();
        (items, r.damage().cloned(), r.complete())
    }

    /// An intact recording yields every message in order with its topic, and its attachment.
    #[test]
    fn reads_every_message_and_attachment() {
        let (items, damage, complete) = read_all(&sample(50, 2000));
        assert!(damage.is_none() && complete);
        let msgs: Vec<&McapMessage> = items
            .iter()
            .filter_map(|i| if let Item::Message(m) = i { Some(m) } else { None })
            .collect();
        assert_eq!(msgs.len(), 50);
        assert!(msgs.iter().enumerate().all(|(i, m)| m.log_time == 1000 + i as u64
            && m.channel.topic == if i % 2 == 0 { "/a" } else { "/b" }));
        assert!(items.iter().any(|i| matches!(i, Item::Attachment(a) if a.name == "rig.json")));
    }

    /// Cut anywhere, a recording yields a prefix of its messages (never a wrong one) and a damage
    /// report whose offset is within one chunk (plus 64 KiB) of the cut; cut after the data end,
    /// every message is there.
    #[test]
    fn truncated_recordings_read_up_to_the_damage() {
        let full = sample(200, 4000);
        let (all, _, _) = read_all(&full);
        for cut in (9..full.len()).step_by(997) {
            let (items, damage, _) = read_all(&full[..cut]);
            assert!(
                items.len() <= all.len() && items[..] == all[..items.len()],
                "cut {cut}: not a prefix"
            );
            let d =
                damage.unwrap_or_else(|| panic!("cut {cut} of {}: no damage reported", full.len()));
            assert!(
                d.offset <= cut as u64 && d.offset + 4000 + 65536 >= cut as u64,
                "cut {cut}: offset {}",
                d.offset
            );
            assert_eq!(
                d.messages_before as usize,
                items.iter().filter(|i| matches!(i, Item::Message(_))).count()
            );
            assert!(d.to_string().contains("damaged at about byte"), "{d}");
        }
    }

    /// Corrupt length fields are refused without allocating them.
    #[test]
    fn corrupt_lengths_are_errors() {
        // A channel record claiming a 4 GB topic.
        let mut rec = vec![1, 0, 1, 0];
        rec.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(check_string_lengths(0x04, &rec).unwrap_err().contains("runs past"));
        assert!(check_string_lengths(0x04, &[1, 0]).is_err());
    }
}
