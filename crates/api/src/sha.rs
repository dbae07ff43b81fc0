//! Content addresses: an artifact (a policy, a checkpoint, a metrics file) is named by the
//! lowercase hex SHA-256 of its bytes, by the coordinator's store and by everyone who uploads or
//! fetches one.

use sha2::{Digest, Sha256};

/// Lowercase hex SHA-256 of some bytes.
pub fn sha256_hex(data: &[u8]) -> String {
    let d = Sha256::digest(data);
    let mut s = String::with_capacity(64);
    for b in d {
        s.push_str(&format!("{b:02x}"));
    }
    s
}

/// 64 lowercase hex digits.
pub fn valid_sha(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_lowercase_hex_sha256() {
        let a = sha256_hex(b"abc");
        assert_eq!(
            a,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        assert!(valid_sha(&a));
        assert!(!valid_sha(&a.to_uppercase()));
        assert!(!valid_sha(&a[1..]));
    }
}
