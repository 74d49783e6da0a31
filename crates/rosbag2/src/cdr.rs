//! CDR as ROS 2 serializes messages (XCDR1, little-endian): a 4-byte encapsulation header
//! `00 01 00 00`, then each field aligned to its own size (at most 8) counted from the end of
//! the header; strings as a `u32` length including the terminating NUL, the bytes, the NUL;
//! sequences as a `u32` count, then the elements.

/// A message being serialized.
#[derive(Debug)]
pub struct Cdr {
    buf: Vec<u8>,
}

impl Default for Cdr {
    fn default() -> Self {
        Self::new()
    }
}

impl Cdr {
    /// A message with the little-endian CDR header.
    pub fn new() -> Self {
        Self { buf: vec![0x00, 0x01, 0x00, 0x00] }
    }

    fn align(&mut self, n: usize) {
        while !(self.buf.len() - 4).is_multiple_of(n) {
            self.buf.push(0);
        }
    }

    pub fn u8(&mut self, v: u8) -> &mut Self {
        self.buf.push(v);
        self
    }

    pub fn u32(&mut self, v: u32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn i32(&mut self, v: i32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f32(&mut self, v: f32) -> &mut Self {
        self.align(4);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    pub fn f64(&mut self, v: f64) -> &mut Self {
        self.align(8);
        self.buf.extend_from_slice(&v.to_le_bytes());
        self
    }

    /// A `string` (UTF-8; a length that does not fit a `u32` cannot occur for the messages
    /// written here, whose strings are short labels and JSON lines).
    pub fn string(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32 + 1);
        self.buf.extend_from_slice(s.as_bytes());
        self.buf.push(0);
        self
    }

    /// A sequence's length.
    pub fn len(&mut self, n: usize) -> &mut Self {
        self.u32(n as u32)
    }

    /// A `uint8[]`.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.len(b.len());
        self.buf.extend_from_slice(b);
        self
    }

    /// The serialized message.
    pub fn finish(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn std_msgs_string_has_ros2s_bytes() {
        // What rclpy's serialize_message(std_msgs.msg.String(data="hi")) returns.
        assert_eq!(Cdr::new().string("hi").finish(), b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00");
    }

    #[test]
    fn doubles_align_to_eight_from_the_header() {
        // int32 then float64: 4 bytes of padding after the int32 (offsets from the header).
        let b = Cdr::new().i32(1).f64(2.0).finish();
        assert_eq!(b.len(), 4 + 4 + 4 + 8);
        assert_eq!(&b[12..], &2.0f64.to_le_bytes());
    }
}
