//! The standard ROS 2 message types an export uses: their `ros2msg` schema texts (the
//! definition, then each type it uses after a line of 80 `=` and `MSG: pkg/Type`, as
//! rosbag2's MCAP storage writes them) and their CDR serialization.

use crate::cdr::Cdr;

/// A message type: its name (`geometry_msgs/msg/PoseStamped`) and its schema text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MsgType {
    /// The type's full name, as a topic's `type` and the schema's name.
    pub name: &'static str,
    /// Its definition.
    definition: &'static str,
    /// The types it uses, each once, in the order their definitions follow.
    uses: &'static [(&'static str, &'static str)],
}

const TIME: (&str, &str) = ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n");
const HEADER: (&str, &str) = ("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n");
const POINT: (&str, &str) = ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n");
const QUATERNION: (&str, &str) =
    ("geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n");
const POSE: (&str, &str) =
    ("geometry_msgs/Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n");
const DIMENSION: (&str, &str) =
    ("std_msgs/MultiArrayDimension", "string label\nuint32 size\nuint32 stride\n");
const LAYOUT: (&str, &str) =
    ("std_msgs/MultiArrayLayout", "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n");

/// `geometry_msgs/msg/PoseStamped`.
pub const POSE_STAMPED: MsgType = MsgType {
    name: "geometry_msgs/msg/PoseStamped",
    definition: "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    uses: &[HEADER, TIME, POSE, POINT, QUATERNION],
};
/// `std_msgs/msg/Float32MultiArray`.
pub const FLOAT32_MULTI_ARRAY: MsgType = MsgType {
    name: "std_msgs/msg/Float32MultiArray",
    definition: "std_msgs/MultiArrayLayout layout\nfloat32[] data\n",
    uses: &[LAYOUT, DIMENSION],
};
/// `std_msgs/msg/String`.
pub const STRING: MsgType = MsgType { name: "std_msgs/msg/String", definition: "string data\n", uses: &[] };
/// `sensor_msgs/msg/Image`.
pub const IMAGE: MsgType = MsgType {
    name: "sensor_msgs/msg/Image",
    definition: "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
    uses: &[HEADER, TIME],
};

impl MsgType {
    /// The `ros2msg` schema text.
    pub fn schema(&self) -> String {
        let mut text = self.definition.to_string();
        for (name, def) in self.uses {
            text.push_str(&"=".repeat(80));
            text.push_str("\nMSG: ");
            text.push_str(name);
            text.push('\n');
            text.push_str(def);
        }
        text
    }
}

/// A `std_msgs/Header`'s fields: the stamp in nanoseconds and the frame.
fn header(c: &mut Cdr, stamp_ns: u64, frame_id: &str) {
    let sec = i32::try_from(stamp_ns / 1_000_000_000).unwrap_or(i32::MAX);
    c.i32(sec).u32((stamp_ns % 1_000_000_000) as u32).string(frame_id);
}

/// A `geometry_msgs/msg/PoseStamped`: `position` (m) and `orientation` (`x, y, z, w`).
pub fn pose_stamped(
    stamp_ns: u64,
    frame_id: &str,
    position: [f64; 3],
    orientation_xyzw: [f64; 4],
) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, stamp_ns, frame_id);
    for v in position.into_iter().chain(orientation_xyzw) {
        c.f64(v);
    }
    c.finish()
}

/// A `std_msgs/msg/Float32MultiArray` of one dimension named `label`.
pub fn float32_multi_array(label: &str, data: &[f32]) -> Vec<u8> {
    let mut c = Cdr::new();
    let n = data.len() as u32;
    c.len(1).string(label).u32(n).u32(n).u32(0).len(data.len());
    for &v in data {
        c.f32(v);
    }
    c.finish()
}

/// A `std_msgs/msg/String`.
pub fn string(data: &str) -> Vec<u8> {
    Cdr::new().string(data).finish()
}

/// A `sensor_msgs/msg/Image` of `rgb8` pixels, rows top first (`rgb.len() == 3·w·h`).
pub fn image_rgb8(stamp_ns: u64, frame_id: &str, width: u32, height: u32, rgb: &[u8]) -> Vec<u8> {
    let mut c = Cdr::new();
    header(&mut c, stamp_ns, frame_id);
    c.u32(height).u32(width).string("rgb8").u8(0).u32(3 * width).bytes(rgb);
    c.finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_schema_lists_each_used_type_once_after_a_separator() {
        let s = POSE_STAMPED.schema();
        assert!(s.starts_with("std_msgs/Header header\n"));
        assert_eq!(s.matches(&"=".repeat(80)).count(), 5);
        assert_eq!(s.matches("MSG: builtin_interfaces/Time\n").count(), 1);
    }

    #[test]
    fn a_pose_is_header_then_seven_aligned_doubles() {
        let b = pose_stamped(1_500_000_000, "world", [1.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]);
        // header: sec 1, nanosec 5e8, frame "world" (4 + 6 bytes) → 18 bytes after the
        // encapsulation; the doubles start at the next multiple of 8 (24).
        assert_eq!(&b[4..8], &1i32.to_le_bytes());
        assert_eq!(&b[8..12], &500_000_000u32.to_le_bytes());
        assert_eq!(&b[4 + 24..4 + 32], &1.0f64.to_le_bytes());
        assert_eq!(b.len(), 4 + 24 + 7 * 8);
    }
}
