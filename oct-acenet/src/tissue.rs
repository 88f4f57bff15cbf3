//! Tissue identification from the layer structure (thesis sec. 4.7, fig. 4.17 b).
//!
//! Healthy colon wall shows its layers in OCT: under the tissue surface (mucosa), the
//! submucosa boundary. Where the submucosa disappears under tissue that is in view, the
//! layered structure is lost, which the thesis uses as the cue for suspicious tissue. The
//! circumference is split into sectors and each is classified from the A-lines where the
//! tissue is present.

use oct_core::SurfaceSet;

use crate::{Error, Result};

/// Class of one angular sector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SectorClass {
    /// The submucosa is present under the tissue surface on enough of the sector.
    Healthy,
    /// The tissue is in view but the submucosa is missing under it.
    Suspicious,
    /// Too little tissue in view to decide (out of view or shadowed).
    NoTissue,
}

impl SectorClass {
    /// One-letter code used in text reports: `H`, `S`, `-`.
    pub fn code(self) -> char {
        match self {
            Self::Healthy => 'H',
            Self::Suspicious => 'S',
            Self::NoTissue => '-',
        }
    }
}

/// One sector's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sector {
    /// First A-line of the sector.
    pub start: usize,
    /// One past its last A-line.
    pub end: usize,
    /// Fraction of the sector's A-lines with tissue in view.
    pub tissue_fraction: f32,
    /// Fraction of those with the submucosa present under the surface.
    pub layered_fraction: f32,
    /// The class.
    pub class: SectorClass,
}

/// Settings of [`identify`].
#[derive(Debug, Clone, PartialEq)]
pub struct TissueParams {
    /// Number of sectors around the circumference.
    pub sectors: usize,
    /// Object holding the tissue surface (its upper boundary).
    pub tissue_object: String,
    /// Object whose presence marks the layered (healthy) structure.
    pub layer_object: String,
    /// Presence threshold (the thesis uses 0.6).
    pub presence_threshold: f32,
    /// A sector needs this fraction of A-lines with tissue to be classified.
    pub min_tissue: f32,
    /// Healthy when at least this fraction of its tissue A-lines shows the layer.
    pub min_layered: f32,
}

impl Default for TissueParams {
    fn default() -> Self {
        Self {
            sectors: 16,
            tissue_object: "mucosa".into(),
            layer_object: "submucosa".into(),
            presence_threshold: 0.6,
            min_tissue: 0.3,
            min_layered: 0.5,
        }
    }
}

/// Classifies each sector of a segmented OCT frame as healthy, suspicious or without tissue.
///
/// ```
/// use oct_acenet::tissue::{SectorClass, TissueParams, identify};
/// use oct_core::{Surface, SurfaceSet};
/// let n = 64;
/// let mucosa = Surface::new("mucosa", vec![40.0; n], vec![60.0; n], vec![1.0; n])?;
/// // The submucosa disappears on the second half of the circumference.
/// let p: Vec<f32> = (0..n).map(|i| if i < n / 2 { 1.0 } else { 0.0 }).collect();
/// let sub = Surface::new("submucosa", vec![60.0; n], vec![80.0; n], p)?;
/// let set = SurfaceSet::new(vec![mucosa, sub])?;
/// let sectors = identify(&set, &TissueParams { sectors: 4, ..TissueParams::default() })?;
/// assert_eq!(sectors[0].class, SectorClass::Healthy);
/// assert_eq!(sectors[3].class, SectorClass::Suspicious);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn identify(surfaces: &SurfaceSet, p: &TissueParams) -> Result<Vec<Sector>> {
    let n = surfaces.n_alines();
    if p.sectors == 0 || p.sectors > n {
        return Err(Error::InvalidParameter {
            name: "sectors",
            value: p.sectors.to_string(),
            expected: "1 to n_alines".into(),
        });
    }
    for (name, v) in
        [("presence_threshold", p.presence_threshold), ("min_tissue", p.min_tissue), ("min_layered", p.min_layered)]
    {
        if !(0.0..=1.0).contains(&v) {
            return Err(Error::InvalidParameter { name, value: v.to_string(), expected: "in [0, 1]".into() });
        }
    }
    let get = |name: &str| {
        surfaces.get(name).ok_or_else(|| Error::InvalidParameter {
            name: "surfaces",
            value: name.to_string(),
            expected: "object missing from the surface set".into(),
        })
    };
    let (tissue, layer) = (get(&p.tissue_object)?, get(&p.layer_object)?);
    Ok((0..p.sectors)
        .map(|k| {
            let (start, end) = (k * n / p.sectors, (k + 1) * n / p.sectors);
            let with_tissue: Vec<usize> =
                (start..end).filter(|&i| tissue.presence()[i] >= p.presence_threshold).collect();
            let layered = with_tissue
                .iter()
                .filter(|&&i| layer.presence()[i] >= p.presence_threshold && layer.upper()[i] >= tissue.upper()[i])
                .count();
            let tissue_fraction = with_tissue.len() as f32 / (end - start) as f32;
            let layered_fraction = if with_tissue.is_empty() { 0.0 } else { layered as f32 / with_tissue.len() as f32 };
            let class = if tissue_fraction < p.min_tissue {
                SectorClass::NoTissue
            } else if layered_fraction >= p.min_layered {
                SectorClass::Healthy
            } else {
                SectorClass::Suspicious
            };
            Sector { start, end, tissue_fraction, layered_fraction, class }
        })
        .collect())
}
