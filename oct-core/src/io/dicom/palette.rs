//! `PALETTE COLOR` lookup tables.

use std::path::Path;

use dicom_dictionary_std::tags;
use dicom_object::DefaultDicomObject;

use super::{format_err, luma};
use crate::Result;

/// A palette (the red, green and blue lookup tables of `PALETTE COLOR`).
#[derive(Clone)]
pub(super) struct Palette {
    first: f32,
    scale: f32,
    rgb: [Vec<f32>; 3],
}

impl Palette {
    pub(super) fn from_obj(path: &Path, obj: &DefaultDicomObject) -> Result<Self> {
        let fmt = |reason: String| format_err(path, reason);
        let pairs = [
            (tags::RED_PALETTE_COLOR_LOOKUP_TABLE_DESCRIPTOR, tags::RED_PALETTE_COLOR_LOOKUP_TABLE_DATA),
            (tags::GREEN_PALETTE_COLOR_LOOKUP_TABLE_DESCRIPTOR, tags::GREEN_PALETTE_COLOR_LOOKUP_TABLE_DATA),
            (tags::BLUE_PALETTE_COLOR_LOOKUP_TABLE_DESCRIPTOR, tags::BLUE_PALETTE_COLOR_LOOKUP_TABLE_DATA),
        ];
        let mut rgb: [Vec<f32>; 3] = Default::default();
        let (mut first, mut bits) = (0.0, 16);
        for (ch, (desc_tag, data_tag)) in pairs.into_iter().enumerate() {
            let desc = obj
                .get(desc_tag)
                .and_then(|e| e.to_multi_int::<i64>().ok())
                .filter(|d| d.len() == 3)
                .ok_or_else(|| fmt(format!("PALETTE COLOR without a 3-value descriptor {desc_tag}")))?;
            let entries = if desc[0] == 0 { 65536 } else { desc[0].clamp(1, 65536) as usize };
            first = desc[1] as f32;
            bits = if desc[2] == 8 { 8 } else { 16 };
            let data = obj.get(data_tag).ok_or_else(|| fmt(format!("PALETTE COLOR without its table {data_tag}")))?;
            let raw = data.to_bytes().map_err(|e| fmt(format!("palette table {data_tag}: {e}")))?;
            let values: Vec<f32> = if bits == 16 {
                raw.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]]) as f32).collect()
            } else {
                raw.iter().map(|&x| x as f32).collect()
            };
            if values.len() < entries {
                return Err(fmt(format!(
                    "palette table {data_tag} has {} entries, its descriptor says {entries}",
                    values.len()
                )));
            }
            rgb[ch] = values[..entries].to_vec();
        }
        let scale = 255.0 / ((1u32 << bits) - 1) as f32;
        Ok(Self { first, scale, rgb })
    }

    pub(super) fn grey(&self, index: f32) -> f32 {
        let at = |t: &Vec<f32>| {
            let i = (index - self.first).clamp(0.0, (t.len() - 1) as f32) as usize;
            t[i] * self.scale
        };
        luma(at(&self.rgb[0]), at(&self.rgb[1]), at(&self.rgb[2]))
    }
}
