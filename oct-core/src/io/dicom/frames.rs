//! Reading a DICOM file frame by frame.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::{OpenFileOptions, file::ReadPreamble};
use ndarray::{Array2, Array3, Axis};

use super::{
    CatheterCentre, DicomKind, DicomMeta, DicomParams, Header, IvoctSteps, Resampler, SampleFormat, Sampler,
    body_offset, format_err, int, read_with, text,
};
use crate::io::{DType, FrameReader, StreamInfo, open_regular, reader};
use crate::{Error, NonFinitePolicy, PolarFrame, Result};

/// Transfer syntaxes whose pixel data are stored as they are, little endian: implicit and
/// explicit VR little endian.
const NATIVE: [&str; 2] = ["1.2.840.10008.1.2", "1.2.840.10008.1.2.1"];

/// Reads a DICOM file frame by frame, with the same frames, steps and metadata as
/// [`super::read_stream`].
///
/// A file with uncompressed little-endian pixel data (implicit or explicit VR little
/// endian, the pixel data last in the file, as acquisition systems and
/// [`super::write_ivoct`] write them) is read in place: only its header is parsed when it
/// opens, and memory is one frame however many frames it holds. Cartesian frames whose
/// catheter centre is not given are read twice: once for the mean frame the centre is found
/// in, once to resample. Any other file (JPEG, RLE or deflate compressed, big endian, data
/// after the pixels) is decoded whole, within [`crate::io::ReadLimits::max_bytes`], and
/// handed out frame by frame; [`DicomReader::is_streamed`] says which.
pub struct DicomReader {
    info: StreamInfo,
    meta: DicomMeta,
    centre: Option<CatheterCentre>,
    next: usize,
    source: Source,
}

enum Source {
    Native(Box<Native>),
    Whole(Array3<f32>),
}

struct Native {
    file: BufReader<File>,
    sampler: Sampler,
    steps: Option<IvoctSteps>,
    resampler: Option<Resampler>,
    buf: Vec<u8>,
}

impl std::fmt::Debug for DicomReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DicomReader")
            .field("info", &self.info)
            .field("next", &self.next)
            .field("streamed", &self.is_streamed())
            .finish()
    }
}

impl DicomReader {
    /// Opens `path`. `opts.limits` bounds the header and one frame for a file read in place,
    /// the whole file and its decoded frames for one decoded whole.
    pub fn open(path: impl AsRef<Path>, opts: &DicomParams) -> Result<Self> {
        let path = path.as_ref();
        match Self::open_native(path, opts)? {
            Some(r) => Ok(r),
            None => Self::open_whole(path, opts),
        }
    }

    /// Whether the frames are read from the file one at a time (else it was decoded whole).
    pub fn is_streamed(&self) -> bool {
        matches!(self.source, Source::Native(_))
    }

    /// What the file said, and the steps the reader applies.
    pub fn meta(&self) -> &DicomMeta {
        &self.meta
    }

    /// The catheter centre Cartesian frames are resampled around.
    pub fn centre(&self) -> Option<&CatheterCentre> {
        self.centre.as_ref()
    }

    fn open_whole(path: &Path, opts: &DicomParams) -> Result<Self> {
        let (stream, meta, centre) = read_with(path, opts)?
            .into_polar(NonFinitePolicy::Reject, opts)
            .map_err(|e| Error::InFile { path: path.to_path_buf(), source: Box::new(e) })?;
        let data = stream.into_inner();
        let (n, a, d) = data.dim();
        let dtype = if meta.bits_stored <= 8 { DType::U8 } else { DType::U16 };
        let info = StreamInfo { path: path.to_path_buf(), format: "DICOM", frames: n, frame_size: (a, d), dtype };
        Ok(Self { info, meta, centre, next: 0, source: Source::Whole(data) })
    }

    /// The reader for a file whose pixel data can be read in place, or `None`.
    fn open_native(path: &Path, opts: &DicomParams) -> Result<Option<Self>> {
        let (mut file, file_len) = open_regular(path)?;
        let mut pre = [0u8; 132];
        let got = read_up_to(&mut file, &mut pre).map_err(|e| Error::io(path, e))?;
        let body = body_offset(path, &pre[..got])? as u64;
        // No declared length before the pixel data may run past the file (dicom-rs
        // allocates at the declared length).
        super::lengths::check(path, &mut file, body, file_len, true)?;
        file.seek(SeekFrom::Start(body)).map_err(|e| Error::io(path, e))?;
        let mut head_reader = BufReader::new(&mut file).take(opts.limits.max_bytes);
        let obj = OpenFileOptions::new()
            .read_preamble(ReadPreamble::Never)
            .read_until(tags::PIXEL_DATA)
            .from_reader(&mut head_reader)
            .map_err(|e| format_err(path, format!("cannot parse: {e}")))?;
        let head = Header::read(path, &obj, None)?;
        if !NATIVE.contains(&head.transfer_syntax.as_str()) {
            return Ok(None);
        }
        let bits_allocated = int(&obj, tags::BITS_ALLOCATED).unwrap_or(0);
        let format = SampleFormat {
            bits_allocated: u16::try_from(bits_allocated).unwrap_or(0),
            bits_stored: int(&obj, tags::BITS_STORED).and_then(|b| u16::try_from(b).ok()).unwrap_or(0),
            signed: int(&obj, tags::PIXEL_REPRESENTATION) == Some(1),
            planar: int(&obj, tags::PLANAR_CONFIGURATION) == Some(1),
            samples: int(&obj, tags::SAMPLES_PER_PIXEL).unwrap_or(1) as usize,
            photometric: text(&obj, tags::PHOTOMETRIC_INTERPRETATION).unwrap_or_else(|| "MONOCHROME2".into()),
        };
        let sampler = Sampler::new(path, &head, format)?;
        let per = sampler.frame_bytes();
        reader::check_frame(path, &opts.limits, (head.rows, head.cols * head.samples), DType::F32)?;
        // The pixel data must be the file's last element, of exactly the frames' length:
        // (7FE0,0010) with VR OB / OW (explicit VR) or without (implicit VR).
        let Some(data_len) = (per as u64).checked_mul(head.n_frames as u64) else { return Ok(None) };
        let stored_len = data_len + (data_len & 1);
        let explicit = head.transfer_syntax == NATIVE[1];
        let header_len = if explicit { 12 } else { 8 };
        let Some(start) = file_len.checked_sub(stored_len) else { return Ok(None) };
        if start < body + header_len || stored_len > u32::MAX as u64 {
            return Ok(None);
        }
        let mut el = [0u8; 12];
        file.seek(SeekFrom::Start(start - header_len)).map_err(|e| Error::io(path, e))?;
        file.read_exact(&mut el[..header_len as usize]).map_err(|e| Error::io(path, e))?;
        let len_bytes = (stored_len as u32).to_le_bytes();
        let tag_ok = el[..4] == [0xE0, 0x7F, 0x10, 0x00];
        let rest_ok = if explicit {
            (&el[4..8] == b"OW\0\0" || &el[4..8] == b"OB\0\0") && el[8..12] == len_bytes
        } else {
            el[4..8] == len_bytes
        };
        if !(tag_ok && rest_ok) {
            return Ok(None);
        }
        let mut meta = head.meta(&obj, sampler.grey, sampler.bits_stored);
        let (steps, resampler, centre, size) = if head.kind == DicomKind::IvoctForProcessing {
            let steps = IvoctSteps::read(path, &obj, head.n_frames, head.rows, head.cols, meta.intensity, opts)?;
            steps.record(&mut meta);
            let size = (steps.n_alines, head.cols);
            (Some(steps), None, None, size)
        } else {
            let mut mean_err = None;
            let centre = Resampler::centre(opts, head.rows, head.cols, || {
                match mean_frame(&mut file, start, per, head.n_frames, &sampler) {
                    Ok(m) => m,
                    Err(e) => {
                        mean_err = Some(Error::io(path, e));
                        Array2::zeros((head.rows, head.cols))
                    }
                }
            })?;
            if let Some(e) = mean_err {
                return Err(e);
            }
            let resampler = Resampler::new(centre, head.rows, head.cols, opts)?;
            let size = (opts.n_alines, resampler.depth());
            (None, Some(resampler), Some(centre), size)
        };
        reader::check_frame(path, &opts.limits, size, DType::F32)?;
        file.seek(SeekFrom::Start(start)).map_err(|e| Error::io(path, e))?;
        let dtype = if sampler.bytes_per == 1 { DType::U8 } else { DType::U16 };
        let info =
            StreamInfo { path: path.to_path_buf(), format: "DICOM", frames: head.n_frames, frame_size: size, dtype };
        let native =
            Native { file: BufReader::with_capacity(1 << 20, file), sampler, steps, resampler, buf: vec![0u8; per] };
        Ok(Some(Self { info, meta, centre, next: 0, source: Source::Native(Box::new(native)) }))
    }
}

/// The mean of `n` stored frames from byte `start` on, summed in frame order as
/// `ndarray`'s `mean_axis` sums them.
fn mean_frame(file: &mut File, start: u64, per: usize, n: usize, sampler: &Sampler) -> std::io::Result<Array2<f32>> {
    file.seek(SeekFrom::Start(start))?;
    let mut r = BufReader::with_capacity(1 << 20, file);
    let mut buf = vec![0u8; per];
    let mut sum: Option<Array2<f32>> = None;
    for _ in 0..n {
        r.read_exact(&mut buf)?;
        let f = sampler.frame(&buf);
        sum = Some(match sum {
            None => f,
            Some(s) => s + &f,
        });
    }
    Ok(sum.expect("at least one frame") / n as f32)
}

fn read_up_to(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match file.read(&mut buf[got..])? {
            0 => break,
            k => got += k,
        }
    }
    Ok(got)
}

impl FrameReader for DicomReader {
    fn info(&self) -> &StreamInfo {
        &self.info
    }

    fn position(&self) -> usize {
        self.next
    }

    fn next_frame(&mut self) -> Result<Option<PolarFrame>> {
        if self.next >= self.info.frames {
            return Ok(None);
        }
        let k = self.next;
        let path = &self.info.path;
        let data = match &mut self.source {
            Source::Whole(all) => all.index_axis(Axis(0), k).to_owned(),
            Source::Native(n) => {
                n.file.read_exact(&mut n.buf).map_err(|e| Error::io(path, e))?;
                let stored = n.sampler.frame(&n.buf);
                match (&n.steps, &n.resampler) {
                    (Some(steps), _) => steps.apply(k, stored.view()),
                    (None, Some(r)) => r
                        .convert(stored.view())
                        .map_err(|e| Error::InFile { path: path.clone(), source: Box::new(e) })?,
                    (None, None) => stored,
                }
            }
        };
        self.next += 1;
        reader::checked_frame(path, k, data, NonFinitePolicy::Reject).map(Some)
    }

    fn dicom(&self) -> Option<(&DicomMeta, Option<&CatheterCentre>)> {
        Some((&self.meta, self.centre.as_ref()))
    }
}
