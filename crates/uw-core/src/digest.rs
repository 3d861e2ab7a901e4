//! The one content digest of the workspace: 64-bit FNV-1a (Fowler-Noll-Vo, offset basis
//! `0xcbf29ce484222325`, prime `0x100000001b3`). Fast and dependency-free; it detects damage
//! and tells results apart, it is not a cryptographic hash.

/// The FNV-1a 64 offset basis (the digest of no bytes).
pub const FNV1A_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV1A_PRIME: u64 = 0x0100_0000_01b3;

/// An FNV-1a 64 digest fed in pieces: `Fnv1a::new().bytes(a).bytes(b).finish()` equals
/// [`fnv1a`] of `a` followed by `b`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Fnv1a(u64);

impl Default for Fnv1a {
    fn default() -> Self {
        Fnv1a::new()
    }
}

impl Fnv1a {
    /// The digest of no bytes.
    pub const fn new() -> Self {
        Fnv1a(FNV1A_OFFSET)
    }

    /// Feeds `bytes`.
    pub fn bytes(mut self, bytes: &[u8]) -> Self {
        self.update(bytes);
        self
    }

    /// Feeds `bytes` in place.
    pub fn update(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ u64::from(b)).wrapping_mul(FNV1A_PRIME);
        }
    }

    /// Feeds `v` as its 8 little-endian bytes.
    pub fn update_u64(&mut self, v: u64) {
        self.update(&v.to_le_bytes());
    }

    /// The digest so far.
    pub const fn finish(&self) -> u64 {
        self.0
    }
}

/// FNV-1a 64 of `bytes`.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    Fnv1a::new().bytes(bytes).finish()
}

/// FNV-1a 64 of the little-endian bytes of `values`' bit patterns (so `-0.0` and `0.0`, or
/// two NaNs of different payloads, differ), as 16 lower-case hex digits.
pub fn f32_digest_hex(values: &[f32]) -> String {
    let mut h = Fnv1a::new();
    for v in values {
        h.update(&v.to_bits().to_le_bytes());
    }
    format!("{:016x}", h.finish())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published FNV-1a 64 test vectors (draft-eastlake-fnv): "", "a", "foobar".
    #[test]
    fn matches_the_reference_vectors() {
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x8594_4171_f739_67e8);
    }

    /// Feeding in pieces gives the digest of the whole; the f32 digest is that of the bits.
    #[test]
    fn pieces_and_floats_agree_with_the_whole() {
        let mut h = Fnv1a::new();
        h.update(b"foo");
        h.update(b"bar");
        assert_eq!(h.finish(), fnv1a(b"foobar"));
        let mut u = Fnv1a::new();
        u.update_u64(7);
        assert_eq!(u.finish(), fnv1a(&7u64.to_le_bytes()));
        let v = [1.5f32, -0.0, f32::INFINITY];
        let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_bits().to_le_bytes()).collect();
        assert_eq!(f32_digest_hex(&v), format!("{:016x}", fnv1a(&bytes)));
        assert_ne!(f32_digest_hex(&[0.0]), f32_digest_hex(&[-0.0]));
    }
}
