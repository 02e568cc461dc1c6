//! Fuzz the WACL v1 decoder: no input may panic it, and anything it accepts has the exact
//! length of its type and survives re-encoding (decode -> encode -> decode -> encode gives the
//! same bytes; reserved bytes are the only ones the first re-encoding may change).
//!
//! Each input is tried twice: as it is, and "framed" (magic, version and a correct CRC written
//! over it), so that the fuzzer also reaches the type, length and payload rules instead of
//! stopping at the magic bytes and the CRC.

#![no_main]

use libfuzzer_sys::fuzz_target;
use wac::fly::protocol::{CRC_LEN, MAGIC, MAX_DATAGRAM_LEN, VERSION, crc32, decode, encode};

fn check(data: &[u8]) {
    let Ok(d) = decode(data) else {
        return;
    };
    assert_eq!(data.len(), d.header.msg_type.datagram_len());
    let mut once = [0u8; MAX_DATAGRAM_LEN];
    let once = encode(&d.message, d.header.seq, d.header.t_send_us, &mut once);
    assert_eq!(once.len(), data.len());
    assert_eq!(once[..16], data[..16], "the header survives");
    let d2 = match decode(once) {
        Ok(d2) => d2,
        Err(e) => panic!("a re-encoded datagram is rejected: {e}"),
    };
    assert_eq!(d2.header, d.header);
    let mut twice = [0u8; MAX_DATAGRAM_LEN];
    let twice = encode(&d2.message, d2.header.seq, d2.header.t_send_us, &mut twice);
    assert_eq!(once, twice);
}

fuzz_target!(|data: &[u8]| {
    check(data);
    if data.len() >= 3 + CRC_LEN {
        let mut framed = data.to_vec();
        framed[..2].copy_from_slice(&MAGIC);
        framed[2] = VERSION;
        let n = framed.len() - CRC_LEN;
        let crc = crc32(&framed[..n]).to_le_bytes();
        framed[n..].copy_from_slice(&crc);
        check(&framed);
    }
});
