//! VTK XML files with binary data, as ParaView and VTK's own readers open them: the XML
//! describes the data set, and every data array is one zlib-compressed block of an appended
//! section (`format="appended"`, `header_type="UInt64"`, `vtkZLibDataCompressor`). Binary
//! arrays load several times faster than ASCII and take a third of the room or less.
//!
//! The layout of a compressed array, from VTK's file-format documentation: a header of
//! 64-bit little-endian integers `[blocks, block size, size of the last partial block (0 when
//! the last is full), compressed size of each block…]`, then the compressed blocks. An
//! array's `offset` is its header's position after the `_` that opens the appended section.

use std::fmt::Write as _;
use std::io::Write as _;

/// Uncompressed bytes per block (VTK's own writers use 32 KiB; larger blocks compress a
/// little better and are still small to inflate).
const BLOCK: usize = 1 << 16;

/// The values of one data array.
pub enum Values<'a> {
    /// `Float32`.
    F32(&'a [f32]),
    /// `Int32`.
    I32(&'a [i32]),
    /// `UInt8`.
    U8(&'a [u8]),
}

impl Values<'_> {
    fn vtk_type(&self) -> &'static str {
        match self {
            Values::F32(_) => "Float32",
            Values::I32(_) => "Int32",
            Values::U8(_) => "UInt8",
        }
    }

    fn le_bytes(&self) -> Vec<u8> {
        match self {
            Values::F32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Values::I32(v) => v.iter().flat_map(|x| x.to_le_bytes()).collect(),
            Values::U8(v) => v.to_vec(),
        }
    }
}

/// A VTK XML document being built: [`Doc::array`] gives each array's element and keeps its
/// data for the appended section, [`Doc::finish`] puts the file together.
#[derive(Default)]
pub struct Doc {
    appended: Vec<u8>,
}

impl Doc {
    /// An empty document.
    pub fn new() -> Doc {
        Doc::default()
    }

    /// The `<DataArray …/>` element of `values` (`components` values a tuple, `name` unless
    /// `None`), whose data go to the appended section.
    pub fn array(&mut self, name: Option<&str>, components: usize, values: Values) -> String {
        let offset = self.appended.len();
        self.appended.extend(compressed(&values.le_bytes()));
        let mut e = format!("<DataArray type=\"{}\"", values.vtk_type());
        if let Some(n) = name {
            let _ = write!(e, " Name=\"{}\"", xml_attr(n));
        }
        let _ = write!(
            e,
            " NumberOfComponents=\"{components}\" format=\"appended\" offset=\"{offset}\"/>"
        );
        e
    }

    /// The file: a `VTKFile` of `kind` (`PolyData`, `UnstructuredGrid`, `ImageData`) holding
    /// `body`, the XML of the data set made with [`Doc::array`].
    pub fn finish(self, kind: &str, body: &str) -> Vec<u8> {
        let mut out = format!(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"{kind}\" version=\"1.0\" \
             byte_order=\"LittleEndian\" header_type=\"UInt64\" \
             compressor=\"vtkZLibDataCompressor\">\n{body}<AppendedData encoding=\"raw\">\n_"
        )
        .into_bytes();
        out.extend_from_slice(&self.appended);
        out.extend_from_slice(b"\n</AppendedData>\n</VTKFile>\n");
        out
    }
}

/// `raw` as one compressed array: the block header, then the zlib streams.
fn compressed(raw: &[u8]) -> Vec<u8> {
    let blocks: Vec<Vec<u8>> = raw
        .chunks(BLOCK)
        .map(|chunk| {
            // Level 1: a mesh frame comes out 10% larger than at zlib's default level 6, and
            // writing a sequence takes a third of the time (docs/performance.md).
            let mut z = flate2::write::ZlibEncoder::new(
                Vec::with_capacity(chunk.len() / 2),
                flate2::Compression::new(1),
            );
            z.write_all(chunk).expect("writes to memory");
            z.finish().expect("writes to memory")
        })
        .collect();
    let mut out =
        Vec::with_capacity(24 + 8 * blocks.len() + blocks.iter().map(Vec::len).sum::<usize>());
    let head = [blocks.len(), BLOCK, raw.len() % BLOCK];
    for v in head.into_iter().chain(blocks.iter().map(Vec::len)) {
        out.extend_from_slice(&(v as u64).to_le_bytes());
    }
    for b in &blocks {
        out.extend_from_slice(b);
    }
    out
}

/// Escapes the XML special characters of an attribute value.
pub fn xml_attr(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
    out
}

/// The bytes of the array at `offset` of a finished document's appended section, inflated by
/// the layout the module documents (for tests of the files' contents).
#[cfg(test)]
pub(crate) fn inflate_at(file: &[u8], offset: usize) -> Vec<u8> {
    use std::io::Read as _;
    let start = file.windows(2).position(|w| w == b"\n_").unwrap() + 2 + offset;
    let word = |i: usize| {
        u64::from_le_bytes(file[start + 8 * i..start + 8 * i + 8].try_into().unwrap()) as usize
    };
    let (n, block, last) = (word(0), word(1), word(2));
    let mut at = start + 24 + 8 * n;
    let mut out = Vec::new();
    for b in 0..n {
        let size = word(3 + b);
        let mut z = flate2::read::ZlibDecoder::new(&file[at..at + size]);
        let mut chunk = Vec::new();
        z.read_to_end(&mut chunk).unwrap();
        let want = if b + 1 == n && last != 0 { last } else { block };
        assert_eq!(chunk.len(), want, "block {b}");
        out.extend(chunk);
        at += size;
    }
    out
}

/// The `offset` attribute of the first `<DataArray` element after `after` in `file`'s XML.
#[cfg(test)]
pub(crate) fn offset_after(file: &[u8], after: &str) -> usize {
    let text = String::from_utf8_lossy(&file[..file.windows(2).position(|w| w == b"\n_").unwrap()]);
    let at = text.find(after).unwrap_or_else(|| panic!("no {after}"));
    text[at..]
        .split("offset=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_are_compressed_blocks_at_their_offsets() {
        let mut doc = Doc::new();
        // Over one block, so the header lists two and a partial last.
        let big: Vec<f32> = (0..20_000).map(|i| i as f32 * 0.5).collect();
        let a = doc.array(Some("big \"one\""), 2, Values::F32(&big));
        let b = doc.array(None, 1, Values::U8(&[]));
        let c = doc.array(Some("ids"), 1, Values::I32(&[-1, 7]));
        assert!(a.starts_with("<DataArray type=\"Float32\" Name=\"big &quot;one&quot;\""));
        assert!(!b.contains("Name="), "{b}");
        let offset = |e: &str| -> usize {
            e.split("offset=\"")
                .nth(1)
                .unwrap()
                .trim_end_matches("\"/>")
                .parse()
                .unwrap()
        };
        assert_eq!(offset(&a), 0);
        let file = doc.finish("PolyData", "<PolyData/>\n");
        let text = String::from_utf8_lossy(&file[..200]).into_owned();
        assert!(text.contains("header_type=\"UInt64\""), "{text}");
        assert!(
            text.contains("compressor=\"vtkZLibDataCompressor\""),
            "{text}"
        );
        let raw: Vec<u8> = big.iter().flat_map(|x| x.to_le_bytes()).collect();
        assert_eq!(inflate_at(&file, offset(&a)), raw);
        assert_eq!(inflate_at(&file, offset(&b)), Vec::<u8>::new());
        assert_eq!(
            inflate_at(&file, offset(&c)),
            [(-1i32).to_le_bytes(), 7i32.to_le_bytes()].concat()
        );
        assert!(file.ends_with(b"\n</AppendedData>\n</VTKFile>\n"));
        // It pays: a smooth array shrinks well below its raw size.
        assert!(
            file.len() < raw.len() / 2,
            "{} of {}",
            file.len(),
            raw.len()
        );
    }
}
