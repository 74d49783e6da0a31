//! The protobuf fields of `tensorflow.Event` (tensorflow/core/util/event.proto) and
//! `tensorflow.Summary` (tensorflow/core/framework/summary.proto) that scalars use:
//!
//! - `Event`: `double wall_time = 1`, `int64 step = 2`, `string file_version = 3`,
//!   `Summary summary = 5`;
//! - `Summary`: `repeated Value value = 1`; `Value`: `string tag = 1`, `float simple_value = 2`.
//!
//! Encoding writes them in field order and leaves out proto3 defaults (a zero `wall_time` or
//! `step`), as protobuf's own serializer does; decoding skips fields it does not know.

/// One scalar of a summary.
#[derive(Debug, Clone, PartialEq)]
pub struct Scalar {
    /// Its tag (`losses/td_loss`).
    pub tag: String,
    /// Its value (`simple_value` is a float32).
    pub value: f32,
}

/// One event: the file's version, or scalars at a step.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Seconds since the Unix epoch.
    pub wall_time: f64,
    /// The global step.
    pub step: i64,
    /// Set on the first event of a file only.
    pub file_version: Option<String>,
    /// The summary's scalars (those with a `simple_value`).
    pub scalars: Vec<Scalar>,
}

const VARINT: u8 = 0;
const FIXED64: u8 = 1;
const LEN: u8 = 2;
const FIXED32: u8 = 5;

fn key(out: &mut Vec<u8>, field: u32, wire: u8) {
    varint(out, u64::from(field << 3 | u32::from(wire)));
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn bytes_field(out: &mut Vec<u8>, field: u32, bytes: &[u8]) {
    key(out, field, LEN);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

impl Event {
    /// The event's protobuf bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        if self.wall_time != 0.0 {
            key(&mut out, 1, FIXED64);
            out.extend_from_slice(&self.wall_time.to_le_bytes());
        }
        if self.step != 0 {
            key(&mut out, 2, VARINT);
            varint(&mut out, self.step as u64);
        }
        if let Some(v) = &self.file_version {
            bytes_field(&mut out, 3, v.as_bytes());
        }
        if !self.scalars.is_empty() {
            let mut summary = Vec::new();
            for s in &self.scalars {
                let mut value = Vec::new();
                bytes_field(&mut value, 1, s.tag.as_bytes());
                key(&mut value, 2, FIXED32);
                value.extend_from_slice(&s.value.to_le_bytes());
                bytes_field(&mut summary, 1, &value);
            }
            bytes_field(&mut out, 5, &summary);
        }
        out
    }

    /// Decodes an event's protobuf bytes; `Err` says what is malformed.
    pub fn decode(data: &[u8]) -> Result<Self, String> {
        let mut event = Event { wall_time: 0.0, step: 0, file_version: None, scalars: Vec::new() };
        for field in Fields(data) {
            match field? {
                (1, Value::Fixed64(b)) => event.wall_time = f64::from_le_bytes(b),
                (2, Value::Varint(v)) => event.step = v as i64,
                (3, Value::Len(b)) => {
                    event.file_version =
                        Some(String::from_utf8(b.to_vec()).map_err(|_| "file_version is not UTF-8")?)
                }
                (5, Value::Len(summary)) => {
                    for value in Fields(summary) {
                        if let (1, Value::Len(v)) = value? {
                            let (mut tag, mut simple) = (None, None);
                            for f in Fields(v) {
                                match f? {
                                    (1, Value::Len(t)) => {
                                        tag = Some(
                                            String::from_utf8(t.to_vec())
                                                .map_err(|_| "a tag is not UTF-8")?,
                                        )
                                    }
                                    (2, Value::Fixed32(x)) => simple = Some(f32::from_le_bytes(x)),
                                    _ => {}
                                }
                            }
                            if let (Some(tag), Some(value)) = (tag, simple) {
                                event.scalars.push(Scalar { tag, value });
                            }
                        }
                    }
                }
                _ => {}
            }
        }
        Ok(event)
    }
}

enum Value<'a> {
    Varint(u64),
    Fixed64([u8; 8]),
    Len(&'a [u8]),
    Fixed32([u8; 4]),
}

/// The fields of one message, in order.
struct Fields<'a>(&'a [u8]);

impl<'a> Fields<'a> {
    fn varint(&mut self) -> Result<u64, String> {
        let mut v = 0u64;
        for shift in (0..64).step_by(7) {
            let (&b, rest) = self.0.split_first().ok_or("a varint runs past the end")?;
            self.0 = rest;
            v |= u64::from(b & 0x7f) << shift;
            if b < 0x80 {
                return Ok(v);
            }
        }
        Err("a varint is longer than 10 bytes".into())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if self.0.len() < n {
            return Err(format!("a field of {n} bytes runs past the end"));
        }
        let (head, rest) = self.0.split_at(n);
        self.0 = rest;
        Ok(head)
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = Result<(u32, Value<'a>), String>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.0.is_empty() {
            return None;
        }
        let field = (|| {
            let k = self.varint()?;
            let number = (k >> 3) as u32;
            let value = match (k & 7) as u8 {
                VARINT => Value::Varint(self.varint()?),
                FIXED64 => Value::Fixed64(self.take(8)?.try_into().expect("8 bytes")),
                LEN => {
                    let n = usize::try_from(self.varint()?).map_err(|_| "a length overflows")?;
                    Value::Len(self.take(n)?)
                }
                FIXED32 => Value::Fixed32(self.take(4)?.try_into().expect("4 bytes")),
                wire => return Err(format!("field {number} has wire type {wire}, which events do not use")),
            };
            Ok((number, value))
        })();
        if field.is_err() {
            self.0 = &[];
        }
        Some(field)
    }
}
