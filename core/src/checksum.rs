//! CRC-32 (IEEE 802.3, reflected, polynomial `0xEDB88320`), the weight
//! blob's checksum, and CRC-32C (Castagnoli, reflected, `0x82F63B78`), the
//! checksum of TensorBoard's record format. A 1 KiB table each, built at
//! compile time; one table look-up per byte.

/// The table of a reflected CRC-32 with polynomial `poly`.
const fn reflected_table(poly: u32) -> [u32; 256] {
    let mut t = [0u32; 256];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u32;
        let mut k = 0;
        while k < 8 {
            c = if c & 1 != 0 { poly ^ (c >> 1) } else { c >> 1 };
            k += 1;
        }
        t[i] = c;
        i += 1;
    }
    t
}

const TABLE: [u32; 256] = reflected_table(0xEDB8_8320);
const TABLE_C: [u32; 256] = reflected_table(0x82F6_3B78);

fn run(table: &[u32; 256], bytes: &[u8]) -> u32 {
    let mut c = !0u32;
    for &b in bytes {
        c = table[((c ^ b as u32) & 0xFF) as usize] ^ (c >> 8);
    }
    !c
}

/// CRC-32 of `bytes`.
///
/// # Examples
///
/// ```
/// assert_eq!(aerocharge_core::checksum::crc32(b"123456789"), 0xCBF4_3926);
/// ```
pub fn crc32(bytes: &[u8]) -> u32 {
    run(&TABLE, bytes)
}

/// CRC-32C (Castagnoli) of `bytes`.
///
/// # Examples
///
/// ```
/// // RFC 3720, B.4: the check value, and 32 zero bytes
/// assert_eq!(aerocharge_core::checksum::crc32c(b"123456789"), 0xE306_9283);
/// assert_eq!(aerocharge_core::checksum::crc32c(&[0; 32]), 0x8A91_36AA);
/// ```
pub fn crc32c(bytes: &[u8]) -> u32 {
    run(&TABLE_C, bytes)
}

#[cfg(test)]
mod tests {
    #[test]
    fn check_value() {
        assert_eq!(super::crc32(b""), 0);
        assert_eq!(super::crc32(b"123456789"), 0xCBF4_3926);
        assert_eq!(
            super::crc32(b"The quick brown fox jumps over the lazy dog"),
            0x414F_A339
        );
    }
}
