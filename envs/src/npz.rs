//! A small NumPy `.npy`/`.npz` reader and writer: the dtypes the dataset format uses (and the common
//! neighbours a user's own files may carry: int32, float64, bool labels), format 1.0 to 3.0, C order,
//! little-endian. Written files are readable by `numpy.load`.

use std::collections::BTreeMap;
use std::io::{Read, Seek, Write};

use zip::write::SimpleFileOptions;

/// One array to store.
#[derive(Debug, Clone, PartialEq)]
pub enum NpyData {
    U8(Vec<u8>),
    Bool(Vec<bool>),
    I64(Vec<i64>),
    F32(Vec<f32>),
    /// Fixed-width unicode strings (`<U{n}`), as `numpy.array(list_of_str)` makes.
    Str(Vec<String>),
}

#[derive(Debug, Clone, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

impl NpyArray {
    pub fn new(shape: Vec<usize>, data: NpyData) -> Self {
        let array = Self { shape, data };
        debug_assert_eq!(
            array.shape.iter().product::<usize>(),
            array.len(),
            "shape does not match data"
        );
        array
    }

    fn len(&self) -> usize {
        match &self.data {
            NpyData::U8(v) => v.len(),
            NpyData::Bool(v) => v.len(),
            NpyData::I64(v) => v.len(),
            NpyData::F32(v) => v.len(),
            NpyData::Str(v) => v.len(),
        }
    }

    fn descr(&self) -> String {
        match &self.data {
            NpyData::U8(_) => "|u1".into(),
            NpyData::Bool(_) => "|b1".into(),
            NpyData::I64(_) => "<i8".into(),
            NpyData::F32(_) => "<f4".into(),
            NpyData::Str(v) => format!(
                "<U{}",
                v.iter()
                    .map(|s| s.chars().count())
                    .max()
                    .unwrap_or(0)
                    .max(1)
            ),
        }
    }

    /// The complete `.npy` file.
    pub fn to_npy(&self) -> Vec<u8> {
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut header = format!(
            "{{'descr': '{}', 'fortran_order': False, 'shape': {shape}, }}",
            self.descr()
        );
        // Magic (6) + version (2) + header length (2) + header + '\n' is padded to a multiple of 64.
        let unpadded = 10 + header.len() + 1;
        header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
        header.push('\n');
        let mut out = Vec::with_capacity(10 + header.len() + self.len() * 8);
        out.extend_from_slice(b"\x93NUMPY\x01\x00");
        out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        out.extend_from_slice(header.as_bytes());
        match &self.data {
            NpyData::U8(v) => out.extend_from_slice(v),
            NpyData::Bool(v) => out.extend(v.iter().map(|&b| u8::from(b))),
            NpyData::I64(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            NpyData::F32(v) => v
                .iter()
                .for_each(|x| out.extend_from_slice(&x.to_le_bytes())),
            NpyData::Str(v) => {
                let width = v
                    .iter()
                    .map(|s| s.chars().count())
                    .max()
                    .unwrap_or(0)
                    .max(1);
                for s in v {
                    let mut n = 0;
                    for c in s.chars() {
                        out.extend_from_slice(&(c as u32).to_le_bytes());
                        n += 1;
                    }
                    out.extend(std::iter::repeat_n(0u8, 4 * (width - n)));
                }
            }
        }
        out
    }
}

/// Writes named arrays as a compressed `.npz` (what `numpy.savez_compressed` makes).
pub fn write_npz<W: Write + Seek>(
    writer: W,
    arrays: &[(&str, NpyArray)],
) -> zip::result::ZipResult<W> {
    let mut zip = zip::ZipWriter::new(writer);
    let options = SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Deflated)
        .large_file(true);
    for (name, array) in arrays {
        zip.start_file(format!("{name}.npy"), options)?;
        zip.write_all(&array.to_npy())?;
    }
    zip.finish()
}

/// Why an `.npz` or `.npy` could not be read. Each names the array concerned.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    #[error("not a readable .npz archive: {0}")]
    Zip(#[from] zip::result::ZipError),
    #[error("reading {name}: {source}")]
    Io {
        name: String,
        source: std::io::Error,
    },
    #[error("{name}: {reason}")]
    Format { name: String, reason: String },
}

/// Largest single array accepted, so a corrupt header cannot ask for an absurd allocation.
pub const MAX_ARRAY_BYTES: u64 = 8 << 30;

/// Reads every array of an `.npz` (compressed or not), keyed by name without the `.npy` suffix.
pub fn read_npz<R: Read + Seek>(reader: R) -> Result<BTreeMap<String, NpyArray>, NpzError> {
    let mut zip = zip::ZipArchive::new(reader)?;
    let mut arrays = BTreeMap::new();
    for i in 0..zip.len() {
        let mut file = zip.by_index(i)?;
        let Some(name) = file.name().strip_suffix(".npy").map(str::to_string) else {
            continue;
        };
        if file.size() > MAX_ARRAY_BYTES {
            return Err(format_error(
                &name,
                format!("{} bytes is more than this reader accepts", file.size()),
            ));
        }
        let mut bytes = Vec::with_capacity(file.size() as usize);
        file.read_to_end(&mut bytes)
            .map_err(|source| NpzError::Io {
                name: name.clone(),
                source,
            })?;
        let array = parse_npy(&name, &bytes)?;
        arrays.insert(name, array);
    }
    Ok(arrays)
}

fn format_error(name: &str, reason: impl Into<String>) -> NpzError {
    NpzError::Format {
        name: name.to_string(),
        reason: reason.into(),
    }
}

/// Parses one `.npy` file.
pub fn parse_npy(name: &str, bytes: &[u8]) -> Result<NpyArray, NpzError> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(format_error(name, "not an .npy array (bad magic)"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        v => {
            return Err(format_error(
                name,
                format!("unsupported .npy format version {v}"),
            ))
        }
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| format_error(name, "truncated or non-text header"))?;
    let field = |key: &str| -> Result<&str, NpzError> {
        let at = header
            .find(&format!("'{key}'"))
            .ok_or_else(|| format_error(name, format!("header lacks {key}")))?;
        Ok(header[at + key.len() + 2..]
            .trim_start()
            .trim_start_matches(':')
            .trim_start())
    };
    let descr = field("descr")?;
    let descr = descr
        .strip_prefix('\'')
        .and_then(|d| d.split('\'').next())
        .unwrap_or_default()
        .to_string();
    if field("fortran_order")?.starts_with("True") {
        return Err(format_error(
            name,
            "Fortran-ordered arrays are not supported; save it C-ordered",
        ));
    }
    let shape_text = field("shape")?;
    let shape_text = shape_text
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| format_error(name, "unreadable shape"))?;
    let shape = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format_error(name, format!("bad dimension {s:?}")))
        })
        .collect::<Result<Vec<usize>, _>>()?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| format_error(name, "shape overflows"))?;
    let body = &bytes[start + header_len..];
    let need = |width: usize| -> Result<&[u8], NpzError> {
        let expected = count
            .checked_mul(width)
            .ok_or_else(|| format_error(name, "shape overflows"))?;
        if body.len() != expected {
            return Err(format_error(
                name,
                format!(
                    "{} data bytes for shape {shape:?} of {descr}, expected {expected}",
                    body.len()
                ),
            ));
        }
        Ok(body)
    };
    let data = match descr.as_str() {
        "|u1" | "<u1" | "u1" => NpyData::U8(need(1)?.to_vec()),
        "|b1" | "<b1" | "b1" => NpyData::Bool(need(1)?.iter().map(|&b| b != 0).collect()),
        "<i8" => NpyData::I64(
            need(8)?
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().unwrap_or_default()))
                .collect(),
        ),
        "<i4" => NpyData::I64(
            need(4)?
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes(c.try_into().unwrap_or_default())))
                .collect(),
        ),
        "<f4" => NpyData::F32(
            need(4)?
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().unwrap_or_default()))
                .collect(),
        ),
        "<f8" => NpyData::F32(
            need(8)?
                .chunks_exact(8)
                .map(|c| f64::from_le_bytes(c.try_into().unwrap_or_default()) as f32)
                .collect(),
        ),
        d if d.starts_with("<U") => {
            let width: usize = d[2..]
                .parse()
                .map_err(|_| format_error(name, format!("bad string width in {d}")))?;
            let raw = need(4 * width)?;
            let strings = raw
                .chunks_exact(4 * width.max(1))
                .map(|s| {
                    s.chunks_exact(4)
                        .map(|c| u32::from_le_bytes(c.try_into().unwrap_or_default()))
                        .take_while(|&c| c != 0)
                        .filter_map(char::from_u32)
                        .collect()
                })
                .collect();
            NpyData::Str(if width == 0 {
                vec![String::new(); count]
            } else {
                strings
            })
        }
        other => {
            return Err(format_error(
                name,
                format!("dtype {other:?} is not supported"),
            ))
        }
    };
    Ok(NpyArray { shape, data })
}

impl NpyArray {
    /// A short dtype name for error messages.
    pub fn dtype_name(&self) -> &'static str {
        match self.data {
            NpyData::U8(_) => "uint8",
            NpyData::Bool(_) => "bool",
            NpyData::I64(_) => "int64",
            NpyData::F32(_) => "float32",
            NpyData::Str(_) => "str",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arrays_round_trip_through_npz() {
        let arrays = [
            (
                "a",
                NpyArray::new(vec![2, 2], NpyData::F32(vec![1.0, -2.5, 3.0, 0.0])),
            ),
            (
                "b",
                NpyArray::new(vec![3], NpyData::I64(vec![-1, 0, 1 << 40])),
            ),
            (
                "c",
                NpyArray::new(vec![2], NpyData::Str(vec!["hand_x".into(), "z".into()])),
            ),
            (
                "d",
                NpyArray::new(vec![2], NpyData::Bool(vec![true, false])),
            ),
            ("e", NpyArray::new(vec![1, 3], NpyData::U8(vec![0, 7, 255]))),
        ];
        let bytes = write_npz(std::io::Cursor::new(Vec::new()), &arrays)
            .unwrap()
            .into_inner();
        let read = read_npz(std::io::Cursor::new(bytes)).unwrap();
        for (name, array) in &arrays {
            assert_eq!(&read[*name], array, "{name}");
        }
    }

    #[test]
    fn damaged_arrays_are_named() {
        let mut npy = NpyArray::new(vec![4], NpyData::F32(vec![0.0; 4])).to_npy();
        npy.truncate(npy.len() - 3);
        let err = parse_npy("factors", &npy).unwrap_err().to_string();
        assert!(
            err.starts_with("factors:") && err.contains("expected 16"),
            "{err}"
        );
        assert!(parse_npy("x", b"garbage")
            .unwrap_err()
            .to_string()
            .contains("bad magic"));
        assert!(read_npz(std::io::Cursor::new(b"not a zip".to_vec())).is_err());
    }

    #[test]
    fn header_is_aligned_and_parsable() {
        let a = NpyArray::new(vec![2, 3], NpyData::F32(vec![0.0; 6]));
        let bytes = a.to_npy();
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert_eq!((10 + header_len) % 64, 0);
        let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
        assert!(
            header.starts_with("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"),
            "{header}"
        );
        assert!(header.ends_with('\n'));
        assert_eq!(bytes.len(), 10 + header_len + 24);
    }

    #[test]
    fn strings_are_fixed_width_utf32() {
        let a = NpyArray::new(vec![2], NpyData::Str(vec!["ab".into(), "c".into()]));
        let bytes = a.to_npy();
        let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
        assert!(std::str::from_utf8(&bytes[10..10 + header_len])
            .unwrap()
            .contains("'<U2'"));
        assert_eq!(
            &bytes[10 + header_len..],
            &[97, 0, 0, 0, 98, 0, 0, 0, 99, 0, 0, 0, 0, 0, 0, 0]
        );
    }
}
