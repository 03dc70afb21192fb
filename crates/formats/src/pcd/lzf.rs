//! LZF, the byte-oriented LZ77 variant of liblzf that PCL uses for `DATA binary_compressed`.
//!
//! Stream format (liblzf `lzf_d.c`), a sequence of chunks, each starting with a control byte:
//! - `ctrl < 32`: a literal run; the next `ctrl + 1` bytes are copied as they are.
//! - otherwise a back reference: `len = ctrl >> 5` (if 7, add the next byte), copy `len + 2`
//!   bytes starting `(((ctrl & 0x1f) << 8) | next) + 1` bytes back in the output. The copy may
//!   overlap the bytes it produces (runs), so it goes byte by byte.
//!
//! The encoder is a simple one-probe hash encoder in the spirit of liblzf's `lzf_c.c`: it only
//! has to produce valid streams, not the same bytes as liblzf.

/// Why a compressed block cannot be decoded. Offsets are into the compressed block.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum LzfError {
    #[error("literal run of {len} bytes at block offset {at} runs past the end of the block")]
    LiteralPastInput { at: usize, len: usize },
    #[error("back reference at block offset {at} is cut off by the end of the block")]
    BackrefPastInput { at: usize },
    #[error("chunk at block offset {at} writes past the stated uncompressed size {size}")]
    OutputOverflow { at: usize, size: usize },
    #[error("back reference at block offset {at} points {distance} bytes back, before the start of the output ({produced} bytes so far)")]
    BackrefBeforeStart {
        at: usize,
        distance: usize,
        produced: usize,
    },
    #[error("a {compressed}-byte block cannot decode to {size} bytes (LZF expands at most {MAX_RATIO}x)")]
    ImpossibleSize { compressed: usize, size: usize },
    #[error("block decodes to {produced} bytes, its header says {size}")]
    SizeMismatch { produced: usize, size: usize },
}

const MAX_LITERAL: usize = 32;
const MAX_OFFSET: usize = 1 << 13;
const MAX_MATCH: usize = 2 + 7 + 255;
const HASH_BITS: u32 = 14;

/// Largest possible expansion: a 3-byte back reference yields at most 264 bytes. Lets readers
/// reject absurd size claims before allocating.
pub const MAX_RATIO: u64 = (MAX_MATCH / 3) as u64;

/// Decodes `input` into `out`, which is resized to exactly `size` bytes. Never panics; every
/// malformed stream is an [`LzfError`] (and `out`'s content is then unspecified).
pub fn decompress(input: &[u8], size: usize, out: &mut Vec<u8>) -> Result<(), LzfError> {
    out.clear();
    // Checked before allocating, so a forged size cannot make us allocate gigabytes.
    if size as u64 > input.len() as u64 * MAX_RATIO {
        return Err(LzfError::ImpossibleSize {
            compressed: input.len(),
            size,
        });
    }
    out.resize(size, 0);
    let mut ip = 0;
    let mut op = 0;
    while ip < input.len() {
        let at = ip;
        let ctrl = input[ip] as usize;
        ip += 1;
        if ctrl < 32 {
            let len = ctrl + 1;
            let lit = input
                .get(ip..ip + len)
                .ok_or(LzfError::LiteralPastInput { at, len })?;
            let dst = out
                .get_mut(op..op + len)
                .ok_or(LzfError::OutputOverflow { at, size })?;
            dst.copy_from_slice(lit);
            ip += len;
            op += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += *input.get(ip).ok_or(LzfError::BackrefPastInput { at })? as usize;
                ip += 1;
            }
            len += 2;
            let low = *input.get(ip).ok_or(LzfError::BackrefPastInput { at })? as usize;
            ip += 1;
            let distance = (((ctrl & 0x1f) << 8) | low) + 1;
            if distance > op {
                return Err(LzfError::BackrefBeforeStart {
                    at,
                    distance,
                    produced: op,
                });
            }
            if op + len > size {
                return Err(LzfError::OutputOverflow { at, size });
            }
            let start = op - distance;
            if distance >= len && len > 32 {
                out.copy_within(start..start + len, op);
            } else {
                // Short (most references: cheaper than a memmove call) or overlapping (the
                // reference repeats bytes it is producing): byte by byte, in order.
                let window = &mut out[start..op + len];
                for k in 0..len {
                    window[distance + k] = window[k];
                }
            }
            op += len;
        }
    }
    if op != size {
        return Err(LzfError::SizeMismatch { produced: op, size });
    }
    Ok(())
}

/// Scratch state of the encoder (the hash table), reusable across calls.
pub struct Compressor {
    /// Last input position + 1 seen for each 3-byte hash (0 = none).
    table: Vec<u32>,
}

impl Default for Compressor {
    fn default() -> Self {
        Compressor::new()
    }
}

impl Compressor {
    pub fn new() -> Self {
        Compressor {
            table: vec![0; 1 << HASH_BITS],
        }
    }

    /// Appends the LZF encoding of `input` to `out`. Inputs longer than `u32::MAX` bytes are
    /// not representable in PCD and must be rejected by the caller.
    pub fn compress(&mut self, input: &[u8], out: &mut Vec<u8>) {
        self.table.fill(0);
        let n = input.len();
        let base = out.len();
        // Worst case: all literals, one control byte per 32.
        out.resize(base + n + n / MAX_LITERAL + 1, 0);
        let buf = &mut out[base..];
        let mut op = 0usize; // next output byte
        let mut ctrl = 0usize; // control byte of the open literal run
        let mut lit = 0usize; // its length so far
        op += 1;
        let mut i = 0usize;
        while i < n {
            // A back-reference needs three bytes to match; the last two are always literals.
            if i + 2 < n {
                let h = hash(input[i], input[i + 1], input[i + 2]);
                let cand = self.table[h] as usize;
                self.table[h] = (i + 1) as u32;
                if cand > 0 {
                    let cand = cand - 1;
                    let distance = i - cand;
                    if distance <= MAX_OFFSET && input[cand..cand + 3] == input[i..i + 3] {
                        let max = MAX_MATCH.min(n - i);
                        let mut len = 3;
                        while len < max && input[cand + len] == input[i + len] {
                            len += 1;
                        }
                        // Close the literal run, or reuse its unused control byte.
                        if lit > 0 {
                            buf[ctrl] = (lit - 1) as u8;
                        } else {
                            op -= 1;
                        }
                        let l = len - 2;
                        let off = distance - 1;
                        if l < 7 {
                            buf[op] = ((l << 5) | (off >> 8)) as u8;
                            op += 1;
                        } else {
                            buf[op] = ((7 << 5) | (off >> 8)) as u8;
                            buf[op + 1] = (l - 7) as u8;
                            op += 2;
                        }
                        buf[op] = (off & 0xff) as u8;
                        op += 1;
                        i += len;
                        // Index the two positions before the next one (as liblzf's fast mode).
                        for k in i.saturating_sub(2)..i {
                            if k + 2 < n {
                                self.table[hash(input[k], input[k + 1], input[k + 2])] =
                                    (k + 1) as u32;
                            }
                        }
                        ctrl = op;
                        op += 1;
                        lit = 0;
                        continue;
                    }
                }
            }
            buf[op] = input[i];
            op += 1;
            lit += 1;
            i += 1;
            if lit == MAX_LITERAL {
                buf[ctrl] = (lit - 1) as u8;
                ctrl = op;
                op += 1;
                lit = 0;
            }
        }
        if lit > 0 {
            buf[ctrl] = (lit - 1) as u8;
        } else {
            op -= 1;
        }
        out.truncate(base + op);
    }
}

#[inline]
fn hash(a: u8, b: u8, c: u8) -> usize {
    let v = (a as u32) << 16 | (b as u32) << 8 | c as u32;
    (v.wrapping_mul(2_654_435_761) >> (32 - HASH_BITS)) as usize
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn roundtrip(data: &[u8]) -> Vec<u8> {
        let mut c = Vec::new();
        Compressor::new().compress(data, &mut c);
        let mut d = Vec::new();
        decompress(&c, data.len(), &mut d).unwrap();
        assert_eq!(d, data);
        c
    }

    #[test]
    fn hand_decoded_stream() {
        // Literal "abc" (ctrl 2), then back reference len 5 (ctrl len field 3), distance 3:
        // copies "abcab" overlapping what it writes.
        let stream = [2, b'a', b'b', b'c', (3 << 5), 2];
        let mut out = Vec::new();
        decompress(&stream, 8, &mut out).unwrap();
        assert_eq!(out, b"abcabcab");
        // Extended length: ctrl len field 7 + next byte 1 = 8, + 2 = 10 bytes of 'a'.
        let stream = [0, b'a', 7 << 5, 1, 0];
        decompress(&stream, 11, &mut out).unwrap();
        assert_eq!(out, vec![b'a'; 11]);
    }

    #[test]
    fn empty_and_tiny_inputs() {
        assert!(roundtrip(b"").is_empty());
        assert_eq!(roundtrip(b"x"), vec![0, b'x']);
        roundtrip(b"xy");
        roundtrip(b"xyz");
    }

    #[test]
    fn repetitive_input_compresses() {
        let data = vec![0x7fu8; 100_000];
        let c = roundtrip(&data);
        // One 3-byte back reference per 264 bytes.
        assert!(c.len() < 100_000 / 264 * 3 + 10, "{}", c.len());
    }

    #[test]
    fn malformed_streams_are_errors() {
        let mut out = Vec::new();
        assert_eq!(
            decompress(&[5, 1, 2], 6, &mut out),
            Err(LzfError::LiteralPastInput { at: 0, len: 6 })
        );
        assert_eq!(
            decompress(&[0, 1, 1 << 5, 4], 3, &mut out),
            Err(LzfError::BackrefBeforeStart {
                at: 2,
                distance: 5,
                produced: 1
            })
        );
        assert_eq!(
            decompress(&[0, 1, 7 << 5], 3, &mut out),
            Err(LzfError::BackrefPastInput { at: 2 })
        );
        assert_eq!(
            decompress(&[1, 1, 2], 1, &mut out),
            Err(LzfError::OutputOverflow { at: 0, size: 1 })
        );
        assert_eq!(
            decompress(&[0, 1], 1000, &mut out),
            Err(LzfError::ImpossibleSize {
                compressed: 2,
                size: 1000
            })
        );
        assert_eq!(
            decompress(&[1, 1, 2], 5, &mut out),
            Err(LzfError::SizeMismatch {
                produced: 2,
                size: 5
            })
        );
    }

    proptest! {
        #[test]
        fn compress_roundtrips(data in proptest::collection::vec(0u8..4, 0..5000)) {
            roundtrip(&data);
        }

        #[test]
        fn compress_roundtrips_any_bytes(data in proptest::collection::vec(any::<u8>(), 0..3000)) {
            roundtrip(&data);
        }

        #[test]
        fn decompress_never_panics(data in proptest::collection::vec(any::<u8>(), 0..200), size in 0usize..2000) {
            let mut out = Vec::new();
            let _ = decompress(&data, size, &mut out);
        }
    }
}
