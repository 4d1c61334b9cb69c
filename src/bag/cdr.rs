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
