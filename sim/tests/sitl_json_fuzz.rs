//! Fuzzing the servo-packet parser: any datagram at all is either a well-formed packet or an
//! error, never a panic; well-formed packets round-trip; every truncation is an error.

use proptest::prelude::*;
use sim::sitl_json::{MAGIC_16, MAGIC_32, ServoPacket, parse_servo_packet};

fn any_packet() -> impl Strategy<Value = ServoPacket> {
    (
        1u16..,
        any::<u32>(),
        prop_oneof![Just(16usize), Just(32usize)],
        proptest::array::uniform32(any::<u16>()),
    )
        .prop_map(|(frame_rate, frame_count, channels, mut pwm)| {
            pwm[channels..].fill(0);
            ServoPacket {
                frame_rate,
                frame_count,
                channels,
                pwm,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..200)) {
        if let Ok(p) = parse_servo_packet(&bytes) {
            let magic = u16::from_le_bytes([bytes[0], bytes[1]]);
            prop_assert!(magic == MAGIC_16 || magic == MAGIC_32);
            prop_assert_eq!(bytes.len(), 8 + 2 * p.channels);
        }
    }

    #[test]
    fn packets_with_a_valid_magic_and_random_tails_never_panic(
        wide in any::<bool>(),
        tail in proptest::collection::vec(any::<u8>(), 0..100),
    ) {
        let mut b = if wide { MAGIC_32 } else { MAGIC_16 }.to_le_bytes().to_vec();
        b.extend(tail);
        let _ = parse_servo_packet(&b);
    }

    #[test]
    fn well_formed_packets_round_trip(p in any_packet()) {
        let b = p.encode();
        prop_assert_eq!(parse_servo_packet(&b), Ok(p));
    }

    #[test]
    fn every_truncation_or_extension_is_rejected(p in any_packet(), cut in 0usize..72, extra in 1usize..8) {
        let b = p.encode();
        let cut = cut % b.len();
        prop_assert!(parse_servo_packet(&b[..cut]).is_err());
        let mut long = b.clone();
        long.extend(std::iter::repeat_n(0u8, extra));
        prop_assert!(parse_servo_packet(&long).is_err());
    }
}
