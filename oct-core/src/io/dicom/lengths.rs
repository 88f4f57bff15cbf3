//! A pass over a DICOM file's element headers before dicom-rs parses it: every declared
//! length must fit in the bytes the file has left.
//!
//! dicom-rs allocates an element's value at its declared length before it reads it, so a
//! 5 KB file whose header claims a 900 MB element costs 900 MB (found by the `dicom` fuzz
//! target). This pass reads only the element headers (tag, VR, length), steps into
//! sequences and items, skips values by seeking, and refuses the first length that runs
//! past the end of the file, naming the element and the byte. Memory is a few bytes.

use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

use crate::{Error, Result};

/// A length of 0xFFFFFFFF: a sequence, item or encapsulated pixel data closed by a delimiter.
const UNDEFINED: u32 = u32::MAX;
/// Explicit-VR value representations with a 2-byte length (PS3.5 7.1.2); every other VR,
/// and any two bytes that are no VR (which dicom-rs reads as UN), has a 2-byte reserved
/// field and a 4-byte length.
const SHORT_VRS: [&[u8; 2]; 21] = [
    b"AE", b"AS", b"AT", b"CS", b"DA", b"DS", b"DT", b"FL", b"FD", b"IS", b"LO", b"LT", b"PN", b"SH", b"SL", b"SS",
    b"ST", b"TM", b"UI", b"UL", b"US",
];

fn long_vr(vr: &[u8; 2]) -> bool {
    !SHORT_VRS.contains(&vr)
}

/// Bytes per value of a binary VR (1 for the others). dicom-rs reads `len / size` values
/// but advances its position by `len`, so a length that is not a whole number of values
/// puts every later header out of step (found by the fuzzer: a UL of 2 bytes).
fn value_size(vr: &[u8; 2]) -> u32 {
    match vr {
        b"US" | b"SS" | b"OW" => 2,
        b"UL" | b"SL" | b"FL" | b"AT" | b"OF" | b"OL" => 4,
        b"FD" | b"OD" | b"SV" | b"UV" | b"OV" => 8,
        _ => 1,
    }
}

/// The VR the standard dictionary gives `tag` (how dicom-rs reads implicit-VR data).
fn dictionary_vr(tag: (u16, u16)) -> Option<[u8; 2]> {
    use dicom_core::dictionary::{DataDictionary, DataDictionaryEntry, VirtualVr};
    let entry = dicom_dictionary_std::StandardDataDictionary.by_tag(dicom_core::Tag(tag.0, tag.1))?;
    match entry.vr() {
        VirtualVr::Exact(vr) => vr.to_string().as_bytes().try_into().ok(),
        _ => None,
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Encoding {
    ImplicitLittle,
    ExplicitLittle,
    ExplicitBig,
}

struct Scan<'a, R> {
    src: &'a mut R,
    path: &'a Path,
    pos: u64,
    end: u64,
}

impl<R: Read + Seek> Scan<'_, R> {
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N]> {
        let mut b = [0u8; N];
        self.src.read_exact(&mut b).map_err(|e| Error::io(self.path, e))?;
        self.pos += N as u64;
        Ok(b)
    }

    fn skip(&mut self, n: u64) -> Result<()> {
        self.pos += n;
        self.src.seek(SeekFrom::Start(self.pos)).map_err(|e| Error::io(self.path, e))?;
        Ok(())
    }

    fn left(&self) -> u64 {
        self.end.saturating_sub(self.pos)
    }

    fn too_long(&self, tag: (u16, u16), at: u64, len: u32) -> Error {
        Error::Format {
            format: "DICOM",
            path: self.path.to_path_buf(),
            offset: at,
            reason: format!(
                "element ({:04X},{:04X}) declares {len} bytes, but the file has {} left after its header",
                tag.0,
                tag.1,
                self.left()
            ),
        }
    }
}

fn u16_of(b: [u8; 2], big: bool) -> u16 {
    if big { u16::from_be_bytes(b) } else { u16::from_le_bytes(b) }
}

fn u32_of(b: [u8; 4], big: bool) -> u32 {
    if big { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) }
}

/// Checks the element lengths of the DICOM file in `src` from `start` (its `DICM` marker)
/// to `end` (its length). With `until_pixels`, stops at the Pixel Data element (the
/// in-place frame reader checks the pixel data's own place and length).
///
/// A deflated data set (transfer syntax 1.2.840.10008.1.2.1.99) is checked up to its file
/// meta group only; its decoded size is bounded by the readers' limits.
pub(super) fn check<R: Read + Seek>(path: &Path, src: &mut R, start: u64, end: u64, until_pixels: bool) -> Result<()> {
    src.seek(SeekFrom::Start(start + 4)).map_err(|e| Error::io(path, e))?;
    let mut s = Scan { src, path, pos: start + 4, end };
    // The file meta group: explicit VR little endian. As dicom-rs reads it: when it starts
    // with its group length (0002,0000), every element that starts within that length
    // belongs to it, whatever its group; without one, the elements of group 0002.
    let mut syntax = Vec::new();
    let mut meta_end: Option<u64> = None;
    while s.left() >= 8 {
        let at = s.pos;
        if meta_end.is_some_and(|end| at >= end) {
            break;
        }
        let head: [u8; 8] = s.bytes()?;
        let tag = (u16::from_le_bytes([head[0], head[1]]), u16::from_le_bytes([head[2], head[3]]));
        if meta_end.is_none() && tag.0 != 0x0002 {
            s.pos = at;
            s.src.seek(SeekFrom::Start(at)).map_err(|e| Error::io(path, e))?;
            break;
        }
        let len = if long_vr(&[head[4], head[5]]) {
            if s.left() < 4 {
                break;
            }
            u32::from_le_bytes(s.bytes()?)
        } else {
            u32::from(u16::from_le_bytes([head[6], head[7]]))
        };
        if u64::from(len) > s.left() {
            return Err(s.too_long(tag, at, len));
        }
        if tag == (0x0002, 0x0000) && len == 4 && at == start + 4 {
            let v: [u8; 4] = s.bytes()?;
            meta_end = Some(s.pos + u64::from(u32::from_le_bytes(v)));
        } else if tag == (0x0002, 0x0010) && len <= 256 {
            let mut v = vec![0u8; len as usize];
            s.src.read_exact(&mut v).map_err(|e| Error::io(path, e))?;
            s.pos += u64::from(len);
            syntax = v;
        } else {
            s.skip(u64::from(len))?;
        }
    }
    let syntax = String::from_utf8_lossy(&syntax).trim_end_matches(['\0', ' ']).to_string();
    let enc = match syntax.as_str() {
        "1.2.840.10008.1.2" => Encoding::ImplicitLittle,
        "1.2.840.10008.1.2.2" => Encoding::ExplicitBig,
        "1.2.840.10008.1.2.1.99" => return Ok(()),
        _ => Encoding::ExplicitLittle,
    };
    let big = enc == Encoding::ExplicitBig;
    let mut fragments = false;
    while s.left() >= 8 {
        let at = s.pos;
        let t: [u8; 4] = s.bytes()?;
        let tag = (u16_of([t[0], t[1]], big), u16_of([t[2], t[3]], big));
        if tag.0 == 0xFFFE {
            // Item and delimiters: a 4-byte length in every encoding.
            let len = u32_of(s.bytes()?, big);
            match tag.1 {
                0xE000 if fragments => {
                    if u64::from(len) > s.left() {
                        return Err(s.too_long(tag, at, len));
                    }
                    s.skip(u64::from(len))?;
                }
                0xE000 if len != UNDEFINED && u64::from(len) > s.left() => return Err(s.too_long(tag, at, len)),
                0xE000 | 0xE00D => {} // an item of a sequence (its elements follow), or its end
                0xE0DD => fragments = false,
                // Any other tag of group FFFE is no item: dicom-rs reads it as a UN element
                // of this length (found by the fuzzer: (FFFE,FFFF) claiming 4.26 GB).
                _ if len == UNDEFINED => {}
                _ if u64::from(len) > s.left() => return Err(s.too_long(tag, at, len)),
                _ => s.skip(u64::from(len))?,
            }
            continue;
        }
        let (len, sequence, vr) = match enc {
            Encoding::ImplicitLittle => (u32_of(s.bytes()?, false), None, dictionary_vr(tag)),
            _ => {
                let vr: [u8; 2] = s.bytes()?;
                let len = if long_vr(&vr) {
                    if s.left() < 6 {
                        return Ok(()); // cut inside a header: dicom-rs says where
                    }
                    let _reserved: [u8; 2] = s.bytes()?;
                    u32_of(s.bytes()?, big)
                } else {
                    u32::from(u16_of(s.bytes()?, big))
                };
                (len, Some(&vr == b"SQ"), Some(vr))
            }
        };
        let pixels = tag == (0x7FE0, 0x0010);
        if pixels && until_pixels {
            return Ok(());
        }
        if len == UNDEFINED {
            // A sequence (or UN) read to its delimiter, or encapsulated pixel data.
            fragments = pixels;
            continue;
        }
        if u64::from(len) > s.left() {
            return Err(s.too_long(tag, at, len));
        }
        if let Some(vr) = vr
            && len % value_size(&vr) != 0
        {
            return Err(Error::Format {
                format: "DICOM",
                path: path.to_path_buf(),
                offset: at,
                reason: format!(
                    "element ({:04X},{:04X}): a {} value of {len} bytes is not a whole number of {}-byte values",
                    tag.0,
                    tag.1,
                    String::from_utf8_lossy(&vr),
                    value_size(&vr)
                ),
            });
        }
        let step_in = match sequence {
            Some(sq) => sq,
            // Implicit VR: a value that starts with an item tag is a sequence.
            None => {
                len >= 8 && {
                    let peek: [u8; 4] = s.bytes()?;
                    s.pos -= 4;
                    s.src.seek(SeekFrom::Start(s.pos)).map_err(|e| Error::io(path, e))?;
                    peek == [0xFE, 0xFF, 0x00, 0xE0]
                }
            }
        };
        if !step_in {
            s.skip(u64::from(len))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    fn meta(syntax: &str) -> Vec<u8> {
        let mut v = syntax.as_bytes().to_vec();
        if v.len() % 2 == 1 {
            v.push(0);
        }
        let mut b = b"DICM".to_vec();
        b.extend_from_slice(&[0x02, 0x00, 0x10, 0x00, b'U', b'I']);
        b.extend_from_slice(&(v.len() as u16).to_le_bytes());
        b.extend_from_slice(&v);
        b
    }

    fn run(b: &[u8]) -> Result<()> {
        check(Path::new("x.dcm"), &mut Cursor::new(b), 0, b.len() as u64, false)
    }

    #[test]
    fn lengths_past_the_end_are_refused_by_element() {
        // Explicit VR LE: (0010,0010) PN of 4 bytes fits; (0008,0016) claiming 900 MB does not.
        let mut b = meta("1.2.840.10008.1.2.1");
        b.extend_from_slice(&[0x10, 0x00, 0x10, 0x00, b'P', b'N', 4, 0, b'A', b'B', b'C', b'D']);
        assert!(run(&b).is_ok());
        b.extend_from_slice(&[0x08, 0x00, 0x16, 0x00, b'O', b'B', 0, 0]);
        b.extend_from_slice(&900_000_000u32.to_le_bytes());
        let e = run(&b).unwrap_err().to_string();
        assert!(e.contains("(0008,0016) declares 900000000 bytes") && e.contains("x.dcm"), "{e}");
        // Implicit VR: the same claim inside a sequence's item is found too.
        let mut b = meta("1.2.840.10008.1.2");
        b.extend_from_slice(&[0x08, 0x00, 0x15, 0x11]);
        b.extend_from_slice(&16u32.to_le_bytes()); // a sequence of one item
        b.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0]);
        b.extend_from_slice(&8u32.to_le_bytes());
        b.extend_from_slice(&[0x08, 0x00, 0x50, 0x11]);
        b.extend_from_slice(&0x7000_0000u32.to_le_bytes());
        let e = run(&b).unwrap_err().to_string();
        assert!(e.contains("(0008,1150)"), "{e}");
        // Two bytes that are no VR are read as UN (dicom-rs does): a 4-byte length after
        // two reserved bytes, here the text "Phan" = 1851877456 (found by the fuzzer).
        let mut b = meta("1.2.840.10008.1.2.1");
        b.extend_from_slice(&[0x10, 0x00, 0x10, 0x00, b'H', b'N', 18, 0]);
        b.extend_from_slice(b"Phantom^Catheter^^");
        let e = run(&b).unwrap_err().to_string();
        assert!(e.contains("(0010,0010) declares 1851877456 bytes"), "{e}");
        // A group-FFFE tag that is no item or delimiter is an element with a length.
        let mut b = meta("1.2.840.10008.1.2.1");
        b.extend_from_slice(&[0xFE, 0xFF, 0xFF, 0xFF]);
        b.extend_from_slice(&0xFDFF_FFFFu32.to_le_bytes());
        let e = run(&b).unwrap_err().to_string();
        assert!(e.contains("(FFFE,FFFF) declares 4261412863"), "{e}");
        // A UL of 2 bytes: dicom-rs would read no value and step 2 bytes out of line.
        let mut b = meta("1.2.840.10008.1.2.1");
        b.extend_from_slice(&[0x28, 0x00, 0x02, 0x01, b'U', b'L', 2, 0, 0, 0]);
        let e = run(&b).unwrap_err().to_string();
        assert!(e.contains("(0028,0102): a UL value of 2 bytes"), "{e}");
        // The same in implicit VR, where the VR comes from the dictionary (US, 2 bytes).
        let mut b = meta("1.2.840.10008.1.2");
        b.extend_from_slice(&[0x28, 0x00, 0x10, 0x00, 3, 0, 0, 0, 1, 2, 3]);
        let e = run(&b).unwrap_err().to_string();
        assert!(e.contains("(0028,0010): a US value of 3 bytes"), "{e}");
        // The meta group's length decides where it ends, as dicom-rs reads it: here it
        // covers a Pixel Data element, so the data set starts after it, in bytes claiming
        // 3 GB (found by the fuzzer), which the in-place reader's pass must see too.
        let mut b = b"DICM".to_vec();
        b.extend_from_slice(&[0x02, 0x00, 0x00, 0x00, b'U', b'L', 4, 0]);
        b.extend_from_slice(&20u32.to_le_bytes());
        b.extend_from_slice(&[0xE0, 0x7F, 0x10, 0x00, b'O', b'B', 0, 0]);
        b.extend_from_slice(&8u32.to_le_bytes());
        b.extend_from_slice(&[7; 8]);
        b.extend_from_slice(&[0x08, 0x00, 0x16, 0x00, b'O', b'B', 0, 0]);
        b.extend_from_slice(&0xB400_C136u32.to_le_bytes());
        let e = check(Path::new("x.dcm"), &mut Cursor::new(&b), 0, b.len() as u64, true).unwrap_err().to_string();
        assert!(e.contains("(0008,0016) declares 3019948342"), "{e}");
        // A meta element that overruns.
        let mut b = b"DICM".to_vec();
        b.extend_from_slice(&[0x02, 0x00, 0x01, 0x00, b'O', b'B', 0, 0]);
        b.extend_from_slice(&1_000_000u32.to_le_bytes());
        assert!(run(&b).unwrap_err().to_string().contains("(0002,0001)"));
    }

    #[test]
    fn encapsulated_fragments_are_skipped_not_parsed() {
        let mut b = meta("1.2.840.10008.1.2.4.50");
        b.extend_from_slice(&[0xE0, 0x7F, 0x10, 0x00, b'O', b'B', 0, 0]);
        b.extend_from_slice(&UNDEFINED.to_le_bytes());
        for frag in [&[][..], &[0xFF, 0xD8, 0x12, 0x34, 0xFE, 0xFF, 0xDD, 0xE0][..]] {
            b.extend_from_slice(&[0xFE, 0xFF, 0x00, 0xE0]);
            b.extend_from_slice(&(frag.len() as u32).to_le_bytes());
            b.extend_from_slice(frag);
        }
        b.extend_from_slice(&[0xFE, 0xFF, 0xDD, 0xE0, 0, 0, 0, 0]);
        assert!(run(&b).is_ok());
        // A fragment that claims more than is there.
        let n = b.len();
        b[n - 8 - 8 - 4..n - 8 - 8].copy_from_slice(&5000u32.to_le_bytes());
        assert!(run(&b).is_err());
    }
}
