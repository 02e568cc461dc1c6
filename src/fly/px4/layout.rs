//! PX4's `.msg` field lists of the pinned release, kept in the repository as data
//! (`src/fly/px4/msg/*.msg`, copied unchanged from PX4/px4_msgs `release/1.16`), and the
//! XCDR1 layout they imply: each field's offset and the body's size.
//!
//! The codec in [`crate::fly::px4::msgs`] writes and reads fields at fixed offsets; its tests
//! compare every offset and every size with the layout computed here from the release's own
//! files, so a layout that drifts from the pinned release fails a test instead of being
//! silently misread on the wire (neither PX4's client nor the agent checks).
//!
//! The rules (OMG DDS-XTypes 1.3, 7.4.1, "XCDR version 1"): fields in declaration order; a
//! primitive of size s (1, 2, 4 or 8) is aligned to s bytes from the start of the body (the
//! bytes after the 4-byte encapsulation header); a fixed array aligns like its element and
//! holds its elements back to back; no padding after the last field. `bool`, `char`, `uint8`
//! and `int8` are one byte. Lines holding `=` are constants, `#` starts a comment.

/// The PX4 release whose message definitions are pinned (PX4/px4_msgs branch `release/1.16`).
pub const PX4_RELEASE: &str = "1.16";
/// The px4_msgs commit the `.msg` files were copied from (branch `release/1.16`).
pub const PX4_MSGS_COMMIT: &str = "392e831c1f659429ca83902e66820d7094591410";

/// The `.msg` files of the messages the link uses, as (type name, file text).
pub const MSG_FILES: [(&str, &str); 6] = [
    ("VehicleOdometry", include_str!("msg/VehicleOdometry.msg")),
    ("VehicleStatus", include_str!("msg/VehicleStatus.msg")),
    (
        "VehicleCommandAck",
        include_str!("msg/VehicleCommandAck.msg"),
    ),
    (
        "OffboardControlMode",
        include_str!("msg/OffboardControlMode.msg"),
    ),
    ("ActuatorMotors", include_str!("msg/ActuatorMotors.msg")),
    ("VehicleCommand", include_str!("msg/VehicleCommand.msg")),
];

/// One field of a message as laid out in XCDR1.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Field {
    /// Field name, as in the `.msg` file.
    pub name: String,
    /// Type name, as in the `.msg` file (`float32`, `uint8`, ...), without the array length.
    pub ty: String,
    /// Size of one element, bytes.
    pub elem_size: usize,
    /// Number of elements (1 for a scalar).
    pub count: usize,
    /// Offset from the start of the body, bytes.
    pub offset: usize,
}

/// A message's layout: its fields and the body size.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    /// The fields in order.
    pub fields: Vec<Field>,
    /// Body size, bytes (the end of the last field).
    pub size: usize,
    /// `MESSAGE_VERSION`, if the file declares one (0 when it does not).
    pub version: u32,
}

impl Layout {
    /// The field called `name`.
    pub fn field(&self, name: &str) -> Option<&Field> {
        self.fields.iter().find(|f| f.name == name)
    }
}

fn primitive_size(ty: &str) -> Option<usize> {
    Some(match ty {
        "bool" | "char" | "uint8" | "int8" | "byte" => 1,
        "uint16" | "int16" => 2,
        "uint32" | "int32" | "float32" => 4,
        "uint64" | "int64" | "float64" => 8,
        _ => return None,
    })
}

/// The XCDR1 layout of a `.msg` file's text. Errors name the line that cannot be read
/// (nested types and unbounded arrays are not needed by the link and not supported).
pub fn parse(text: &str) -> Result<Layout, String> {
    let mut fields = Vec::new();
    let mut at = 0usize;
    let mut version = 0u32;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        if let Some((lhs, rhs)) = line.split_once('=') {
            let mut words = lhs.split_whitespace();
            if words.nth(1) == Some("MESSAGE_VERSION") {
                version = rhs.trim().parse().map_err(|_| {
                    format!("line {}: MESSAGE_VERSION is not a number: {raw}", i + 1)
                })?;
            }
            continue;
        }
        let mut words = line.split_whitespace();
        let (Some(ty), Some(name), None) = (words.next(), words.next(), words.next()) else {
            return Err(format!("line {}: not 'type name': {raw}", i + 1));
        };
        let (base, count) = match ty.split_once('[') {
            Some((base, rest)) => {
                let n = rest
                    .strip_suffix(']')
                    .and_then(|n| n.parse::<usize>().ok())
                    .ok_or_else(|| format!("line {}: not a fixed array: {raw}", i + 1))?;
                (base, n)
            }
            None => (ty, 1),
        };
        let size = primitive_size(base)
            .ok_or_else(|| format!("line {}: unsupported type {base}: {raw}", i + 1))?;
        at = at.div_ceil(size) * size;
        fields.push(Field {
            name: name.to_string(),
            ty: base.to_string(),
            elem_size: size,
            count,
            offset: at,
        });
        at += size * count;
    }
    Ok(Layout {
        fields,
        size: at,
        version,
    })
}

/// The layout of one of [`MSG_FILES`] by type name.
pub fn layout_of(type_name: &str) -> Result<Layout, String> {
    let (_, text) = MSG_FILES
        .iter()
        .find(|(n, _)| *n == type_name)
        .ok_or_else(|| format!("no .msg file for {type_name}"))?;
    parse(text).map_err(|e| format!("{type_name}.msg: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_constants_comments_arrays_and_alignment() {
        let l = parse(
            "uint32 MESSAGE_VERSION = 3\n# a comment\nuint64 t # us\nuint8 A = 1\nuint8 a\n\
             float32[3] v\nuint16 w\nfloat64 d\nbool b\n",
        )
        .unwrap();
        let got: Vec<(&str, usize)> = l
            .fields
            .iter()
            .map(|f| (f.name.as_str(), f.offset))
            .collect();
        assert_eq!(
            got,
            [
                ("t", 0),
                ("a", 8),
                ("v", 12),
                ("w", 24),
                ("d", 32),
                ("b", 40)
            ]
        );
        assert_eq!((l.size, l.version), (41, 3));
        assert!(
            parse("Foo bar\n")
                .unwrap_err()
                .contains("unsupported type Foo")
        );
        assert!(parse("uint8[] x\n").unwrap_err().contains("fixed array"));
        assert!(parse("uint8 x y\n").unwrap_err().contains("line 1"));
    }

    #[test]
    fn the_pinned_release_sizes() {
        // The sizes of the reference (checked there by serialising these field lists with
        // Cyclone DDS) and the message versions that decide the topic suffixes.
        for (name, size, version) in [
            ("VehicleOdometry", 114, 0),
            ("ActuatorMotors", 68, 0),
            ("OffboardControlMode", 15, 0),
            ("VehicleCommand", 56, 0),
            ("VehicleStatus", 80, 1),
            ("VehicleCommandAck", 25, 0),
        ] {
            let l = layout_of(name).unwrap();
            assert_eq!((l.size, l.version), (size, version), "{name}");
        }
        let c = layout_of("VehicleCommand").unwrap();
        let sc = c.field("source_component").unwrap();
        assert_eq!(
            (sc.ty.as_str(), sc.offset),
            ("uint16", 52),
            "1.16: a u16 at 52"
        );
    }
}
