//! CDR (XCDR1) encoding of the [`crate::msgs`] structs, as ROS 2 puts them on the wire
//! and rosbag2 stores them in a bag.
//!
//! A serialized message is a 4-byte encapsulation header followed by the body. The header
//! is `00 01 00 00` for little-endian plain CDR (what every ROS 2 middleware on x86 and
//! ARM writes), `00 00 00 00` for big-endian. Primitives are aligned to their own size
//! counted from the start of the body (so a `float64` after a `uint32` gets 4 bytes of
//! padding); strings are a `uint32` length including the terminating NUL, the bytes and
//! the NUL; sequences are a `uint32` count then the elements; fixed arrays have no count.

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::msgs::{ColorRGBA, Header, Marker, MarkerArray};

/// Encapsulation header of little-endian plain CDR.
pub const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Encapsulation header of big-endian plain CDR.
pub const CDR_BE: [u8; 4] = [0x00, 0x00, 0x00, 0x00];

/// Why a message could not be encoded or decoded.
#[derive(Debug, thiserror::Error)]
pub enum CdrError {
    /// Fewer than the 4 bytes of the encapsulation header.
    #[error("CDR message of {0} bytes is too short for the 4-byte encapsulation header")]
    TooShort(usize),
    /// An encapsulation other than plain CDR (e.g. XCDR2 or parameter lists).
    #[error("unsupported CDR encapsulation {0:02x} {1:02x} (expected plain CDR 00 01 or 00 00)")]
    Encapsulation(u8, u8),
    /// The body does not decode as the expected type.
    #[error("CDR body does not decode as {type_name}: {source}")]
    Body {
        /// The type that was expected.
        type_name: &'static str,
        /// What the decoder found.
        source: cdr_encoding::Error,
    },
    /// Bytes left over after the message: the data is of another type.
    #[error("{extra} bytes left over after decoding {type_name}: not a message of this type")]
    Trailing {
        /// The type that was expected.
        type_name: &'static str,
        /// How many bytes were left.
        extra: usize,
    },
    /// The value could not be serialized.
    #[error("cannot serialize {type_name}: {source}")]
    Serialize {
        /// The type that was being serialized.
        type_name: &'static str,
        /// What the encoder reported.
        source: cdr_encoding::Error,
    },
}

/// Serializes `value` as little-endian CDR, encapsulation header included.
pub fn encode<T: Serialize>(value: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::with_capacity(256);
    out.extend_from_slice(&CDR_LE);
    cdr_encoding::to_writer::<T, byteorder::LittleEndian, _>(&mut out, value).map_err(
        |source| CdrError::Serialize {
            type_name: std::any::type_name::<T>(),
            source,
        },
    )?;
    Ok(out)
}

/// [`encode`] of a [`MarkerArray`] into `out` (cleared first, its allocation reused):
/// the same bytes, written field by field without serde: on this machine a 100-agent
/// crowd step's 701 markers in about 65 us instead of 130 us
/// (`benches/markers.rs`, `markers_cdr/100` against `markers_cdr_serde/100`, both
/// with the build). Sequence lengths are written as `u32`, as [`encode`] writes them.
pub fn encode_marker_array_into(array: &MarkerArray, out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&CDR_LE);
    let mut w = Body(out);
    w.u32(array.markers.len() as u32);
    for m in &array.markers {
        w.marker(m);
    }
}

/// A CDR body being written after the 4-byte encapsulation header: every primitive is
/// aligned to its size counted from the body's start.
struct Body<'a>(&'a mut Vec<u8>);

impl Body<'_> {
    #[inline(always)]
    fn align(&mut self, size: usize) {
        let len = self.0.len();
        let pad = (size - (len - CDR_LE.len()) % size) % size;
        // Eight zeros, then back to the padding (at most 7): one store, no memset call.
        self.0.extend_from_slice(&[0; 8]);
        self.0.truncate(len + pad);
    }
    #[inline(always)]
    fn u32(&mut self, v: u32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    #[inline(always)]
    fn i32(&mut self, v: i32) {
        self.align(4);
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    #[inline(always)]
    fn f32s<const N: usize>(&mut self, v: [f32; N]) {
        self.align(4);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    #[inline(always)]
    fn f64s<const N: usize>(&mut self, v: [f64; N]) {
        self.align(8);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    #[inline(always)]
    fn bool(&mut self, v: bool) {
        self.0.push(u8::from(v));
    }
    #[inline(always)]
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32 + 1);
        self.0.extend_from_slice(s.as_bytes());
        self.0.push(0);
    }
    #[inline(always)]
    fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
    }
    #[inline(always)]
    fn header(&mut self, h: &Header) {
        self.i32(h.stamp.sec);
        self.u32(h.stamp.nanosec);
        self.str(&h.frame_id);
    }
    #[inline(always)]
    fn colour(&mut self, c: &ColorRGBA) {
        self.f32s([c.r, c.g, c.b, c.a]);
    }
    fn marker(&mut self, m: &Marker) {
        // Room for every fixed-size field and the padding: one capacity check.
        self.0.reserve(
            320 + m.header.frame_id.len()
                + m.ns.len()
                + m.points.len() * 24
                + m.colors.len() * 16
                + m.text.len(),
        );
        self.header(&m.header);
        self.str(&m.ns);
        self.i32(m.id);
        self.i32(m.r#type);
        self.i32(m.action);
        let (p, q) = (&m.pose.position, &m.pose.orientation);
        self.f64s([p.x, p.y, p.z, q.x, q.y, q.z, q.w]);
        self.f64s([m.scale.x, m.scale.y, m.scale.z]);
        self.colour(&m.color);
        self.i32(m.lifetime.sec);
        self.u32(m.lifetime.nanosec);
        self.bool(m.frame_locked);
        self.u32(m.points.len() as u32);
        for p in &m.points {
            self.f64s([p.x, p.y, p.z]);
        }
        self.u32(m.colors.len() as u32);
        for c in &m.colors {
            self.colour(c);
        }
        self.str(&m.texture_resource);
        self.header(&m.texture.header);
        self.str(&m.texture.format);
        self.bytes(&m.texture.data);
        self.u32(m.uv_coordinates.len() as u32);
        for uv in &m.uv_coordinates {
            self.f32s([uv.u, uv.v]);
        }
        self.str(&m.text);
        self.str(&m.mesh_resource);
        self.str(&m.mesh_file.filename);
        self.bytes(&m.mesh_file.data);
        self.bool(m.mesh_use_embedded_materials);
    }
}

/// Deserializes one message of type `T` from CDR bytes (either byte order).
///
/// Up to 3 trailing bytes are accepted (some middlewares pad the payload to a multiple
/// of 4); more means the bytes are not a `T`.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CdrError> {
    if bytes.len() < 4 {
        return Err(CdrError::TooShort(bytes.len()));
    }
    let body = &bytes[4..];
    let type_name = std::any::type_name::<T>();
    let body_err = |source| CdrError::Body { type_name, source };
    let (value, used) = match (bytes[0], bytes[1]) {
        (0x00, 0x01) => {
            cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body).map_err(body_err)?
        }
        (0x00, 0x00) => {
            cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body).map_err(body_err)?
        }
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    let extra = body.len().saturating_sub(used);
    if extra > 3 {
        return Err(CdrError::Trailing { type_name, extra });
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::*;

    #[test]
    fn clock_is_header_then_sec_and_nanosec_little_endian() {
        let bytes = encode(&Clock {
            clock: Time {
                sec: 3,
                nanosec: 500,
            },
        })
        .expect("encodes");
        assert_eq!(bytes, vec![0, 1, 0, 0, 3, 0, 0, 0, 0xf4, 1, 0, 0]);
    }

    #[test]
    fn strings_carry_length_with_nul_and_doubles_align_to_eight() {
        // Header{stamp{0,0}, frame_id "ab"} then child_frame_id "" then pose...
        let odom = Odometry {
            header: Header {
                stamp: Time::default(),
                frame_id: "ab".into(),
            },
            child_frame_id: String::new(),
            ..Default::default()
        };
        let bytes = encode(&odom).expect("encodes");
        let body = &bytes[4..];
        // stamp (8) + len 3 (4) + "ab\0" (3) -> offset 15, pad to 16, child len 1, "\0"
        assert_eq!(&body[8..12], &[3, 0, 0, 0]);
        assert_eq!(&body[12..15], b"ab\0");
        assert_eq!(body[15], 0, "padding before the next uint32");
        assert_eq!(&body[16..20], &[1, 0, 0, 0]);
        assert_eq!(body[20], 0);
        // offset 21 -> pose.position.x starts at 24 (8-aligned), 3 bytes padding
        assert_eq!(&body[21..24], &[0, 0, 0]);
        // orientation w = 1.0 at 24 + 3*8 + 3*8
        assert_eq!(&body[72..80], &1.0f64.to_le_bytes());
        // 36 + 36 covariance doubles and 6 twist doubles after the 7 pose doubles
        assert_eq!(body.len(), 24 + 8 * (7 + 36 + 6 + 36));
    }

    #[test]
    fn risk_state_round_trips_exactly() {
        let msg = RiskStateMsg {
            header: Header {
                stamp: Time::from_nanos(1_234_567_891),
                frame_id: "world".into(),
            },
            name: "agent_3".into(),
            risk: 0.1 + 0.2,
            neighbour_ids: vec!["agent_0".into(), "a".into()],
            neighbour_risks: vec![1e-300, f64::MAX],
            neighbour_shares: vec![0.25, 0.75],
            neighbour_bounds: vec![-1.5, 3.0],
            neighbour_allowances: vec![-0.375, 0.0],
            nominal: Vector3 {
                x: -0.5,
                y: 1.0 / 3.0,
                z: 0.0,
            },
            command: Vector3 {
                x: 0.1,
                y: -0.2,
                z: 0.0,
            },
            status: RiskStateMsg::STATUS_RELAXED,
            solve_time_us: 0.0,
            allocation: "gated".into(),
            share_gate: 0.1,
            split: "relclip".into(),
            relaxation: "staged".into(),
            alpha: 0.95,
            c: 0.1,
            sensing_range: 3.0,
            observed_ids: vec!["a".into()],
            observed_stamps: vec![Time::from_nanos(1_134_567_891)],
            observed_stale: vec![true],
            spec_ids: vec!["agent_3".into()],
            spec_stamps: vec![Time::from_nanos(7)],
            unobserved_ids: vec!["b".into()],
        };
        let back: RiskStateMsg = decode(&encode(&msg).expect("encodes")).expect("decodes");
        assert_eq!(back, msg);
    }

    #[test]
    fn the_hand_written_marker_array_encoding_is_byte_for_byte_serdes() {
        let odd = Marker {
            header: Header {
                stamp: Time::from_nanos(1_500_000_007),
                frame_id: "a frame".into(),
            },
            ns: "ns".into(),
            id: -3,
            r#type: Marker::LINE_LIST,
            action: Marker::DELETE,
            pose: Pose {
                position: Point {
                    x: 1.5,
                    y: -2.0,
                    z: f64::NAN,
                },
                ..Pose::default()
            },
            scale: Vector3 {
                x: 0.1,
                y: 0.2,
                z: 0.3,
            },
            color: ColorRGBA {
                r: 0.1,
                g: 0.2,
                b: 0.3,
                a: 0.4,
            },
            lifetime: Duration { sec: 2, nanosec: 9 },
            frame_locked: true,
            points: vec![Point::default(); 3],
            colors: vec![ColorRGBA::default(); 3],
            texture_resource: "tex".into(),
            texture: CompressedImage {
                header: Header::default(),
                format: "png".into(),
                data: vec![1, 2, 3, 4, 5],
            },
            uv_coordinates: vec![UVCoordinate { u: 0.5, v: 0.25 }],
            text: "a\nR=0.125".into(),
            mesh_resource: "m".into(),
            mesh_file: MeshFile {
                filename: "f.dae".into(),
                data: vec![7; 7],
            },
            mesh_use_embedded_materials: true,
        };
        let mut out = vec![9; 3];
        for markers in [
            vec![],
            vec![Marker::default()],
            vec![odd.clone(), Marker::default(), odd],
        ] {
            let array = MarkerArray { markers };
            encode_marker_array_into(&array, &mut out);
            assert_eq!(out, encode(&array).expect("encodes"));
        }
    }

    #[test]
    fn big_endian_messages_decode() {
        let le = encode(&Clock {
            clock: Time { sec: 1, nanosec: 2 },
        })
        .expect("encodes");
        let mut be = CDR_BE.to_vec();
        be.extend_from_slice(&[0, 0, 0, 1, 0, 0, 0, 2]);
        let a: Clock = decode(&le).expect("le");
        let b: Clock = decode(&be).expect("be");
        assert_eq!(a, b);
    }

    #[test]
    fn short_foreign_and_mistyped_data_give_typed_errors() {
        assert!(matches!(
            decode::<Clock>(&[0, 1]),
            Err(CdrError::TooShort(2))
        ));
        assert!(matches!(
            decode::<Clock>(&[0, 7, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8]),
            Err(CdrError::Encapsulation(0, 7))
        ));
        let odom = encode(&Odometry::default()).expect("encodes");
        assert!(matches!(
            decode::<Clock>(&odom),
            Err(CdrError::Trailing { .. })
        ));
        assert!(matches!(
            decode::<Odometry>(&odom[..40]),
            Err(CdrError::Body { .. })
        ));
    }
}
