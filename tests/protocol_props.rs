//! Property tests of the WACL v1 codec: no input panics the decoder; every message round-trips
//! bit-exactly; truncated, extended and bit-flipped datagrams are always rejected.

use proptest::prelude::*;
use wac::fly::protocol::{
    CRC_LEN, Cmd, Command, DecodeError, HEADER_LEN, MAGIC, MAX_DATAGRAM_LEN, Message, Mode, Motors,
    MsgType, Pose, Reason, Status, VERSION, crc32, decode, encode,
};

/// Any f32 bit pattern, NaNs and infinities included.
fn f32_bits() -> impl Strategy<Value = f32> {
    any::<u32>().prop_map(f32::from_bits)
}

fn f32s<const N: usize>() -> impl Strategy<Value = [f32; N]> {
    proptest::array::uniform::<_, N>(f32_bits())
}

fn mode() -> impl Strategy<Value = Mode> {
    (0u8..4).prop_map(|b| Mode::from_u8(b).unwrap())
}

fn reason() -> impl Strategy<Value = Reason> {
    (0u8..9).prop_map(|b| Reason::from_u8(b).unwrap())
}

fn message() -> impl Strategy<Value = Message> {
    let pose = (
        any::<u64>(),
        any::<[u8; 3]>(),
        f32s::<3>(),
        f32s::<4>(),
        f32s::<3>(),
        f32s::<3>(),
        f32s::<3>(),
        f32s::<3>(),
    )
        .prop_map(|(t, [frame, valid, reset], p, q, v, w, pv, ov)| {
            Message::Pose(Pose {
                t_sample_us: t,
                frame,
                valid,
                reset_counter: reset,
                position: p,
                q,
                velocity: v,
                angular_velocity: w,
                position_variance: pv,
                orientation_variance: ov,
            })
        });
    let motors = (any::<u64>(), any::<u32>(), mode(), reason(), f32s::<4>()).prop_map(
        |(t, seq, mode, reason, control)| {
            Message::Motors(Motors {
                t_sample_us: t,
                pose_seq: seq,
                mode,
                reason,
                control,
            })
        },
    );
    let command = ((1u8..6), f32s::<3>()).prop_map(|(c, param)| {
        Message::Command(Command {
            cmd: Cmd::from_u8(c).unwrap(),
            param,
        })
    });
    let status = (mode(), reason(), any::<[u32; 5]>(), f32_bits(), f32s::<3>()).prop_map(
        |(mode, reason, n, loop_us, target)| {
            Message::Status(Status {
                mode,
                reason,
                rx_pose_ok: n[0],
                rx_rejected: n[1],
                rx_foreign: n[2],
                rx_stale: n[3],
                last_cmd_seq: n[4],
                last_loop_us: loop_us,
                target,
            })
        },
    );
    prop_oneof![pose, motors, command, status]
}

fn encoded(m: &Message, seq: u32, t: u64) -> Vec<u8> {
    let mut buf = [0u8; MAX_DATAGRAM_LEN];
    encode(m, seq, t, &mut buf).to_vec()
}

/// The byte offsets of reserved fields (the decoder ignores them, the encoder writes 0).
fn reserved(msg_type: MsgType) -> &'static [usize] {
    match msg_type {
        MsgType::Pose => &[HEADER_LEN + 11],
        MsgType::Motors => &[HEADER_LEN + 14, HEADER_LEN + 15],
        MsgType::Command => &[HEADER_LEN + 1, HEADER_LEN + 2, HEADER_LEN + 3],
        MsgType::Status => &[HEADER_LEN + 2, HEADER_LEN + 3],
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..256)) {
        if let Ok(d) = decode(&bytes) {
            // Only a datagram with the right length and CRC can pass.
            prop_assert_eq!(bytes.len(), d.header.msg_type.datagram_len());
        }
    }

    #[test]
    fn well_framed_random_payloads_never_panic_and_re_encode(
        type_byte in 1u8..5,
        seq in any::<u32>(),
        t in any::<u64>(),
        payload in proptest::collection::vec(any::<u8>(), 88),
    ) {
        let msg_type = MsgType::from_u8(type_byte).unwrap();
        let mut b = Vec::with_capacity(MAX_DATAGRAM_LEN);
        b.extend_from_slice(&MAGIC);
        b.push(VERSION);
        b.push(type_byte);
        b.extend_from_slice(&seq.to_le_bytes());
        b.extend_from_slice(&t.to_le_bytes());
        b.extend_from_slice(&payload[..msg_type.payload_len()]);
        let crc = crc32(&b);
        b.extend_from_slice(&crc.to_le_bytes());
        match decode(&b) {
            Ok(d) => {
                prop_assert_eq!(d.header.seq, seq);
                prop_assert_eq!(d.header.t_send_us, t);
                // Re-encoding gives the same bytes but for the reserved ones (and so the CRC).
                let again = encoded(&d.message, seq, t);
                let n = again.len() - CRC_LEN;
                for i in 0..n {
                    if !reserved(msg_type).contains(&i) {
                        prop_assert_eq!(again[i], b[i], "byte {}", i);
                    }
                }
            }
            Err(e) => prop_assert!(matches!(e, DecodeError::Field { .. }), "{e:?}"),
        }
    }

    #[test]
    fn every_message_round_trips_bit_exactly(m in message(), seq in any::<u32>(), t in any::<u64>()) {
        let bytes = encoded(&m, seq, t);
        prop_assert_eq!(bytes.len(), m.msg_type().datagram_len());
        let d = decode(&bytes).unwrap();
        prop_assert_eq!(d.header.msg_type, m.msg_type());
        prop_assert_eq!((d.header.seq, d.header.t_send_us), (seq, t));
        // Compare through the bytes: NaN != NaN, but its bits survive.
        prop_assert_eq!(encoded(&d.message, seq, t), bytes);
    }

    #[test]
    fn truncated_and_extended_datagrams_are_rejected(
        m in message(),
        cut in 0usize..MAX_DATAGRAM_LEN,
        extra in proptest::collection::vec(any::<u8>(), 1..16),
    ) {
        let bytes = encoded(&m, 1, 2);
        let cut = cut % bytes.len();
        prop_assert!(decode(&bytes[..cut]).is_err());
        let mut longer = bytes.clone();
        longer.extend_from_slice(&extra);
        prop_assert!(decode(&longer).is_err());
    }

    #[test]
    fn one_to_three_flipped_bits_are_rejected(
        m in message(),
        flips in proptest::collection::btree_set(0usize..(MAX_DATAGRAM_LEN * 8), 1..=3),
    ) {
        let mut bytes = encoded(&m, 3, 4);
        let nbits = bytes.len() * 8;
        let flips: std::collections::BTreeSet<usize> = flips.into_iter().map(|b| b % nbits).collect();
        for bit in &flips {
            bytes[bit / 8] ^= 1 << (bit % 8);
        }
        // CRC-32 has Hamming distance >= 4 at these lengths: 1 to 3 flipped bits anywhere
        // (header, payload or trailer) are always caught, if the framing checks do not first.
        prop_assert!(decode(&bytes).is_err(), "flips {:?}", flips);
    }
}

#[test]
fn crc_check_value() {
    assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
}
