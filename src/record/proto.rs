//! Foxglove's `CompressedImage` in its protobuf form, written and read by
//! hand (four fields do not need a code generator), and the schema MCAP
//! readers decode it with: the `FileDescriptorSet` of
//! `foxglove/CompressedImage.proto` and the `google/protobuf/timestamp.proto`
//! it imports.

/// The schema's name, as MCAP readers look it up.
pub const SCHEMA_NAME: &str = "foxglove.CompressedImage";

/// Protobuf wire types used here.
const VARINT: u64 = 0;
const I64: u64 = 1;
const LEN: u64 = 2;
const I32: u64 = 5;

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8 & 0x7f) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn key(out: &mut Vec<u8>, field: u64, wire: u64) {
    varint(out, (field << 3) | wire);
}

fn bytes_field(out: &mut Vec<u8>, field: u64, data: &[u8]) {
    key(out, field, LEN);
    varint(out, data.len() as u64);
    out.extend_from_slice(data);
}

fn varint_field(out: &mut Vec<u8>, field: u64, v: u64) {
    key(out, field, VARINT);
    varint(out, v);
}

/// One `foxglove.CompressedImage`, as the recorder writes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CompressedImage<'a> {
    /// Capture time, ns (station clock).
    pub timestamp_ns: u64,
    /// The coordinate frame of the image.
    pub frame_id: &'a str,
    /// The compressed image bytes.
    pub data: &'a [u8],
    /// `jpeg`, `png`, …
    pub format: &'a str,
}

impl CompressedImage<'_> {
    /// The message's protobuf bytes (proto3: default values left out).
    pub fn encode(&self) -> Vec<u8> {
        let mut ts = Vec::with_capacity(12);
        let seconds = self.timestamp_ns / 1_000_000_000;
        let nanos = self.timestamp_ns % 1_000_000_000;
        if seconds != 0 {
            varint_field(&mut ts, 1, seconds);
        }
        if nanos != 0 {
            varint_field(&mut ts, 2, nanos);
        }
        let mut out = Vec::with_capacity(self.data.len() + 32);
        bytes_field(&mut out, 1, &ts);
        if !self.data.is_empty() {
            bytes_field(&mut out, 2, self.data);
        }
        if !self.format.is_empty() {
            bytes_field(&mut out, 3, self.format.as_bytes());
        }
        if !self.frame_id.is_empty() {
            bytes_field(&mut out, 4, self.frame_id.as_bytes());
        }
        out
    }
}

/// A `CompressedImage` could not be read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("foxglove.CompressedImage: {0}")]
pub struct ProtoError(&'static str);

/// Reads one varint at `*at`.
fn read_varint(buf: &[u8], at: &mut usize) -> Result<u64, ProtoError> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *buf
            .get(*at)
            .ok_or(ProtoError("the message ends inside a number"))?;
        *at += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(ProtoError("a number runs over 10 bytes"))
}

/// One field: number, wire type, a varint's value, a length-delimited field's bytes.
type Field<'a> = (u64, u64, u64, &'a [u8]);

/// The fields of a message (fixed-size ones skipped).
fn fields(buf: &[u8]) -> Result<Vec<Field<'_>>, ProtoError> {
    let mut at = 0;
    let mut out = Vec::new();
    while at < buf.len() {
        let k = read_varint(buf, &mut at)?;
        let (field, wire) = (k >> 3, k & 7);
        match wire {
            VARINT => out.push((field, wire, read_varint(buf, &mut at)?, &buf[0..0])),
            LEN => {
                let n = usize::try_from(read_varint(buf, &mut at)?)
                    .map_err(|_| ProtoError("a field is too long"))?;
                let end = at
                    .checked_add(n)
                    .filter(|&e| e <= buf.len())
                    .ok_or(ProtoError("a field runs past the message's end"))?;
                out.push((field, wire, 0, &buf[at..end]));
                at = end;
            }
            I64 | I32 => {
                let n = if wire == I64 { 8 } else { 4 };
                if at + n > buf.len() {
                    return Err(ProtoError("a fixed-size field runs past the end"));
                }
                at += n;
            }
            _ => return Err(ProtoError("unknown wire type")),
        }
    }
    Ok(out)
}

/// What the replay needs of a `CompressedImage`: its time, format and bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DecodedImage<'a> {
    /// The image's timestamp, ns.
    pub timestamp_ns: u64,
    /// `jpeg`, …
    pub format: String,
    /// The compressed bytes.
    pub data: &'a [u8],
}

/// Reads a `CompressedImage` (unknown fields skipped).
pub fn decode(buf: &[u8]) -> Result<DecodedImage<'_>, ProtoError> {
    let mut img = DecodedImage {
        timestamp_ns: 0,
        format: String::new(),
        data: &[],
    };
    for (field, wire, _, bytes) in fields(buf)? {
        match (field, wire) {
            (1, LEN) => {
                let mut s = 0u64;
                let mut n = 0u64;
                for (f, w, v, _) in fields(bytes)? {
                    match (f, w) {
                        (1, VARINT) => s = v,
                        (2, VARINT) => n = v,
                        _ => {}
                    }
                }
                img.timestamp_ns = s.saturating_mul(1_000_000_000).saturating_add(n);
            }
            (2, LEN) => img.data = bytes,
            (3, LEN) => img.format = String::from_utf8_lossy(bytes).into_owned(),
            _ => {}
        }
    }
    Ok(img)
}

/// `FieldDescriptorProto` types and labels used here.
const TYPE_INT64: u64 = 3;
const TYPE_INT32: u64 = 5;
const TYPE_STRING: u64 = 9;
const TYPE_MESSAGE: u64 = 11;
const TYPE_BYTES: u64 = 12;
const LABEL_OPTIONAL: u64 = 1;

/// One `FieldDescriptorProto`.
fn field_descriptor(name: &str, json: &str, number: u64, ty: u64, type_name: &str) -> Vec<u8> {
    let mut f = Vec::new();
    bytes_field(&mut f, 1, name.as_bytes());
    varint_field(&mut f, 3, number);
    varint_field(&mut f, 4, LABEL_OPTIONAL);
    varint_field(&mut f, 5, ty);
    if !type_name.is_empty() {
        bytes_field(&mut f, 6, type_name.as_bytes());
    }
    bytes_field(&mut f, 10, json.as_bytes());
    f
}

/// One `FileDescriptorProto` holding one message.
fn file_descriptor(
    name: &str,
    package: &str,
    deps: &[&str],
    message: &str,
    fields: &[Vec<u8>],
) -> Vec<u8> {
    let mut msg = Vec::new();
    bytes_field(&mut msg, 1, message.as_bytes());
    for f in fields {
        bytes_field(&mut msg, 2, f);
    }
    let mut file = Vec::new();
    bytes_field(&mut file, 1, name.as_bytes());
    bytes_field(&mut file, 2, package.as_bytes());
    for d in deps {
        bytes_field(&mut file, 3, d.as_bytes());
    }
    bytes_field(&mut file, 4, &msg);
    bytes_field(&mut file, 12, b"proto3");
    file
}

/// The schema data of the `/camera/image` channel: a `FileDescriptorSet`
/// with `google/protobuf/timestamp.proto` and then
/// `foxglove/CompressedImage.proto` (dependencies first).
pub fn descriptor_set() -> Vec<u8> {
    let timestamp = file_descriptor(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        &[],
        "Timestamp",
        &[
            field_descriptor("seconds", "seconds", 1, TYPE_INT64, ""),
            field_descriptor("nanos", "nanos", 2, TYPE_INT32, ""),
        ],
    );
    let image = file_descriptor(
        "foxglove/CompressedImage.proto",
        "foxglove",
        &["google/protobuf/timestamp.proto"],
        "CompressedImage",
        &[
            field_descriptor(
                "timestamp",
                "timestamp",
                1,
                TYPE_MESSAGE,
                ".google.protobuf.Timestamp",
            ),
            field_descriptor("frame_id", "frameId", 4, TYPE_STRING, ""),
            field_descriptor("data", "data", 2, TYPE_BYTES, ""),
            field_descriptor("format", "format", 3, TYPE_STRING, ""),
        ],
    );
    let mut set = Vec::new();
    bytes_field(&mut set, 1, &timestamp);
    bytes_field(&mut set, 1, &image);
    set
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_reads_back_as_written() {
        let data = [0xffu8, 0xd8, 1, 2, 3, 0xff, 0xd9];
        let img = CompressedImage {
            timestamp_ns: 12_345_678_901,
            frame_id: "camera",
            data: &data,
            format: "jpeg",
        };
        let bytes = img.encode();
        let back = decode(&bytes).unwrap();
        assert_eq!(back.timestamp_ns, 12_345_678_901);
        assert_eq!(back.format, "jpeg");
        assert_eq!(back.data, &data);
    }

    #[test]
    fn the_encoding_is_protobufs_own() {
        // Timestamp {seconds: 1, nanos: 5}, format "jpeg": bytes as protoc writes them.
        let img = CompressedImage {
            timestamp_ns: 1_000_000_005,
            frame_id: "",
            data: &[],
            format: "jpeg",
        };
        assert_eq!(
            img.encode(),
            vec![0x0a, 4, 0x08, 1, 0x10, 5, 0x1a, 4, b'j', b'p', b'e', b'g']
        );
    }

    #[test]
    fn a_cut_message_is_an_error_not_a_panic() {
        let img = CompressedImage {
            timestamp_ns: 7,
            frame_id: "camera",
            data: &[1; 300],
            format: "jpeg",
        };
        let bytes = img.encode();
        for n in 0..bytes.len() {
            if let Ok(d) = decode(&bytes[..n]) {
                assert!(d.data.len() <= 300);
            }
        }
        assert!(decode(&bytes[..bytes.len() - 1]).is_err());
    }

    #[test]
    fn large_numbers_take_several_bytes() {
        let mut out = Vec::new();
        varint(&mut out, 300);
        assert_eq!(out, vec![0xac, 0x02]);
        let mut at = 0;
        assert_eq!(read_varint(&out, &mut at).unwrap(), 300);
    }
}
