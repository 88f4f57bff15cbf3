#!/usr/bin/env python3
"""Writes the DICOM test fixtures of `oct_core::io::dicom` and what pydicom decodes from them.

Run from this folder, in a venv with the pinned packages:

    python3 -m venv /tmp/pyd && /tmp/pyd/bin/pip install pydicom==3.0.2 numpy pillow
    /tmp/pyd/bin/python make_fixtures.py

Every `*.dcm` here is written by this script from seeded numbers; every `*_expected.npy` is
pydicom's own decode of that file (`ds.pixel_array`), carried through the documented steps in
numpy (padding removed, seam rolled to row 0, Z offset shifted, colour converted to grey with
the BT.601 luma weights 0.299 / 0.587 / 0.114). The Rust tests compare against those arrays,
so the reader is checked against an independent decoder, not against itself.

With `--pydicom-example OUT.npy` it also writes the grey decode of pydicom's bundled
`examples_ybr_color.dcm` (30 frames, JPEG baseline, YBR_FULL_422) to OUT.npy, for the
`pydicom_example` test that runs when `OCT_PYDICOM_EXAMPLE` points at that .dcm and
`OCT_PYDICOM_EXAMPLE_EXPECTED` at OUT.npy. That file is not committed: its origin is a
clinical data set whose licence the wheel does not state.
"""

import io
import sys

import numpy as np
import pydicom
from PIL import Image
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.encaps import encapsulate
from pydicom.uid import (
    ExplicitVRLittleEndian,
    JPEGBaseline8Bit,
    generate_uid,
)

LUMA = np.array([0.299, 0.587, 0.114])
UID_ROOT = "1.2.826.0.1.3680043.8.498."  # pydicom's root for generated UIDs


def base(sop_class, modality, transfer_syntax, seed):
    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = sop_class
    meta.MediaStorageSOPInstanceUID = generate_uid(UID_ROOT, entropy_srcs=[str(seed)])
    meta.TransferSyntaxUID = transfer_syntax
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = sop_class
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.StudyInstanceUID = generate_uid(UID_ROOT, entropy_srcs=[str(seed), "study"])
    ds.SeriesInstanceUID = generate_uid(UID_ROOT, entropy_srcs=[str(seed), "series"])
    ds.Modality = modality
    ds.PatientName = "Phantom^Synthetic"
    ds.PatientID = "SYNTH-%d" % seed
    return ds


def ivoct_processing():
    """For Processing: polar, 3 frames of 64 A-lines + 8 padded rows, 48 samples, u16, LOG."""
    rng = np.random.default_rng(19)
    n_frames, n_alines, pad, depth = 3, 64, 8, 48
    seams, z_offsets = [5, 17, 40], [3, -2, 0]
    theta = np.arange(n_alines) / n_alines * 2 * np.pi
    frames = np.zeros((n_frames, n_alines + pad, depth), np.uint16)
    for k in range(n_frames):
        wall = 20 + 6 * np.sin(theta + 0.7 * k)  # tissue surface, in samples
        d = np.arange(depth)[None, :]
        img = 400 + 3000 * np.exp(-((d - 4) ** 2) / 2.0)  # sheath near the catheter
        img = img + 20000 * (d >= wall[:, None]) * np.exp(-(d - wall[:, None]) / 12.0)
        img = img + rng.normal(0, 300, (n_alines, depth))
        img = np.roll(img, seams[k], axis=0)  # acquisition starts elsewhere than the seam
        frames[k, :n_alines] = np.clip(img, 0, 65535).astype(np.uint16)
        frames[k, n_alines:] = rng.integers(0, 65535, (pad, depth))  # arbitrary padding
    ds = base("1.2.840.10008.5.1.4.1.1.14.2", "IVOCT", ExplicitVRLittleEndian, 1)
    ds.PresentationIntentType = "FOR PROCESSING"
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.NumberOfFrames = n_frames
    ds.Rows, ds.Columns = n_alines + pad, depth
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 16, 15, 0
    ds.PixelIntensityRelationship = "LOG"
    ds.ALineRate = 50000
    ds.ALinesPerFrame = n_alines + pad
    ds.ALinePixelSpacing = 0.0125
    ds.FirstALineLocation = 90.0
    ds.OCTZOffsetApplied = "NO"
    ds.RefractiveIndexApplied = "YES"
    per_frame = []
    for k in range(n_frames):
        content = Dataset()
        content.OCTZOffsetCorrection = z_offsets[k]
        content.SeamLineIndex = seams[k]
        content.NumberOfPaddedALines = pad
        item = Dataset()
        item.IntravascularOCTFrameContentSequence = [content]
        per_frame.append(item)
    ds.PerFrameFunctionalGroupsSequence = per_frame
    ds.PixelData = frames.tobytes()
    ds.save_as("ivoct_processing.dcm", enforce_file_format=True)

    px = pydicom.dcmread("ivoct_processing.dcm").pixel_array.astype(np.float32)
    out = np.zeros((n_frames, n_alines, depth), np.float32)
    for k in range(n_frames):
        f = np.roll(px[k, :n_alines], -seams[k], axis=0)
        z = z_offsets[k]
        if z > 0:
            out[k, :, z:] = f[:, : depth - z]
        elif z < 0:
            out[k, :, : depth + z] = f[:, -z:]
        else:
            out[k] = f
    np.save("ivoct_processing_expected.npy", out)


def ivoct_presentation():
    """For Presentation: Cartesian, 2 frames of 90 x 100, u8, catheter off the image centre."""
    rng = np.random.default_rng(20)
    rows, cols, centre = 90, 100, (52.0, 41.0)  # (col, row)
    r, c = np.mgrid[0:rows, 0:cols]
    rho = np.hypot(c - centre[0], r - centre[1])
    phi = np.arctan2(r - centre[1], c - centre[0])
    frames = np.zeros((2, rows, cols), np.uint8)
    for k in range(2):
        sheath = 230 * np.exp(-((rho - 7.0) ** 2) / 1.5)
        wall = 22 + 4 * np.sin(2 * phi + k)
        tissue = 160 * (rho >= wall) * np.exp(-(rho - wall) / 10.0)
        img = 10 + sheath + tissue + rng.normal(0, 6, (rows, cols))
        frames[k] = np.clip(img, 0, 255).astype(np.uint8)
    ds = base("1.2.840.10008.5.1.4.1.1.14.1", "IVOCT", ExplicitVRLittleEndian, 2)
    ds.PresentationIntentType = "FOR PRESENTATION"
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.NumberOfFrames = 2
    ds.Rows, ds.Columns = rows, cols
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
    ds.PixelSpacing = [0.02, 0.02]
    ds.PixelData = frames.tobytes()
    ds.save_as("ivoct_presentation.dcm", enforce_file_format=True)
    px = pydicom.dcmread("ivoct_presentation.dcm").pixel_array.astype(np.float32)
    np.save("ivoct_presentation_expected.npy", px)


def ivus_ybr_jpeg():
    """IVUS as ultrasound multi-frame: 6 frames of 64 x 80, YBR_FULL_422 JPEG baseline."""
    rng = np.random.default_rng(21)
    n, rows, cols = 6, 64, 80
    r, c = np.mgrid[0:rows, 0:cols]
    rho = np.hypot(c - 40, r - 32)
    fragments = []
    for k in range(n):
        lumen = 14 + 2 * np.sin(k)
        grey = 30 + 180 * (rho > lumen) * np.exp(-(rho - lumen) / 9.0) + rng.normal(0, 12, (rows, cols))
        rgb = np.stack([grey, grey * 0.9, grey * 0.7 + 20 * (c > 60)], axis=-1)
        im = Image.fromarray(np.clip(rgb, 0, 255).astype(np.uint8), "RGB")
        buf = io.BytesIO()
        im.save(buf, format="JPEG", quality=92, subsampling=1)  # 4:2:2
        fragments.append(buf.getvalue())
    ds = base("1.2.840.10008.5.1.4.1.1.3.1", "IVUS", JPEGBaseline8Bit, 3)
    ds.SamplesPerPixel = 3
    ds.PhotometricInterpretation = "YBR_FULL_422"
    ds.PlanarConfiguration = 0
    ds.NumberOfFrames = n
    ds.Rows, ds.Columns = rows, cols
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
    ds.FrameTime = 33.3
    ds.IVUSAcquisition = "MOTOR_PULLBACK"
    ds.IVUSPullbackRate = 0.5
    ds.IVUSPullbackStartFrameNumber = 1
    ds.IVUSPullbackStopFrameNumber = n
    ds.PixelData = encapsulate(fragments)
    ds["PixelData"].VR = "OB"
    ds.save_as("ivus_ybr_jpeg.dcm", enforce_file_format=True)
    np.save("ivus_ybr_jpeg_expected.npy", grey_of(pydicom.dcmread("ivus_ybr_jpeg.dcm")))


def us_rgb_planar():
    """Ultrasound multi-frame, native RGB with planar configuration 1, 2 frames of 20 x 24."""
    rng = np.random.default_rng(22)
    rgb = rng.integers(0, 256, (2, 20, 24, 3), dtype=np.uint8)
    ds = base("1.2.840.10008.5.1.4.1.1.3.1", "US", ExplicitVRLittleEndian, 4)
    ds.SamplesPerPixel = 3
    ds.PhotometricInterpretation = "RGB"
    ds.PlanarConfiguration = 1
    ds.NumberOfFrames = 2
    ds.Rows, ds.Columns = 20, 24
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
    ds.FrameTimeVector = [0.0, 40.0]
    ds.PixelData = np.ascontiguousarray(rgb.transpose(0, 3, 1, 2)).tobytes()
    ds.save_as("us_rgb_planar.dcm", enforce_file_format=True)
    np.save("us_rgb_planar_expected.npy", grey_of(pydicom.dcmread("us_rgb_planar.dcm")))


def us_palette():
    """Ultrasound multi-frame, PALETTE COLOR with 8-bit indices and 16-bit LUT entries."""
    rng = np.random.default_rng(23)
    idx = rng.integers(0, 256, (2, 16, 18), dtype=np.uint8)
    ramp = np.arange(256)
    red = (ramp * 257).astype(np.uint16)
    green = ((255 - ramp) * 257).astype(np.uint16)
    blue = ((ramp // 2) * 257).astype(np.uint16)
    ds = base("1.2.840.10008.5.1.4.1.1.3.1", "US", ExplicitVRLittleEndian, 5)
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "PALETTE COLOR"
    ds.NumberOfFrames = 2
    ds.Rows, ds.Columns = 16, 18
    ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 8, 8, 7, 0
    for colour, lut in (("Red", red), ("Green", green), ("Blue", blue)):
        setattr(ds, colour + "PaletteColorLookupTableDescriptor", [256, 0, 16])
        setattr(ds, colour + "PaletteColorLookupTableData", lut.tobytes())
    ds.PixelData = idx.tobytes()
    ds.save_as("us_palette.dcm", enforce_file_format=True)
    d = pydicom.dcmread("us_palette.dcm")
    rgb = pydicom.pixels.apply_color_lut(d.pixel_array, d).astype(np.float64) / 257.0
    np.save("us_palette_expected.npy", (rgb @ LUMA).astype(np.float32))


def grey_of(ds):
    """pydicom's RGB decode (it converts YBR to RGB itself) to BT.601 luma, as f32."""
    px = ds.pixel_array.astype(np.float64)
    return (px @ LUMA).astype(np.float32)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--pydicom-example":
        from pydicom.data import get_testdata_file

        np.save(sys.argv[2], grey_of(pydicom.dcmread(get_testdata_file("examples_ybr_color.dcm"))))
        print(get_testdata_file("examples_ybr_color.dcm"))
        sys.exit(0)
    ivoct_processing()
    ivoct_presentation()
    ivus_ybr_jpeg()
    us_rgb_planar()
    us_palette()
