"""Robotic endoscopic OCT from NumPy (the endoscopic-oct Rust crates).

Frames are polar, ``(n_alines, depth)``; streams ``(n_frames, n_alines, depth)``. Input
arrays may be float32, uint8 or uint16 (values kept, except where a function says it
scales); float64 is converted with a ``UserWarning``; other dtypes and shapes raise
``ValueError``. File errors raise ``OSError`` (``FileExistsError`` for a refused
overwrite); other failures raise :class:`OctError`. The work runs with the GIL released.
"""

from os import PathLike
from typing import Any, Callable, Dict, Literal, Optional, Sequence, Tuple, TypedDict, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.NDArray[Union[np.float32, np.uint8, np.uint16, np.float64]]
F32 = npt.NDArray[np.float32]
F64 = npt.NDArray[np.float64]
StrPath = Union[str, PathLike[str]]

class OctError(Exception):
    """An error that is neither bad input (ValueError) nor a file system failure (OSError):
    a malformed file, a model that does not load, a solver that did not converge."""

class Corrected:
    """The result of one :meth:`Stabilizer.push`."""

    index: int
    """Index of the frame in the stream."""
    frame: F32
    """The corrected frame ``(n_alines, depth)``."""
    warp: F32
    """The final warp ``(n_alines,)``: raw A-line ``i`` shows true position ``i + warp[i]``."""
    relative: Optional[F32]
    """The warp against the previous raw frame (None for the first frame)."""
    quality: Optional[float]
    """Mean path correlation of the relative warp (None for the first frame)."""
    rotation: float
    """Group rotation estimate (A-lines)."""
    rotation_confidence: float
    """Normalised peak correlation of the rotation's band, in [-1, 1]."""
    gate: Literal["fused", "warp-only", "rotation-only"]
    """What the fusion's innovation gate decided for this frame."""
    timings: dict[str, float]
    """Stage times in ms: correlation, warp_estimate, rotation, fusion_warp, wall."""

class StreamResult(TypedDict):
    frames: F32
    warps: F32
    rotation: F32
    quality: F32
    gate: list[str]

class Stabilizer:
    """Online NURD correction of a polar stream, frame by frame (causal).

    estimator: "gs" (graph search + sheath FFT rotation, classical), "cnn" (both learned
    branches), "cnn-a" (learned warp + sheath FFT), "cnn-b" (graph search + learned
    rotation). weights: a folder with ``warp/`` and / or ``rotation/`` model folders written
    by ``train-denurd`` (default: the shipped weights). rotation: the classical rotation,
    "sheath" or "consensus". reference: a fixed reference frame (default: the first pushed
    frame). One push at a time per stabiliser (it is sequential); separate stabilisers run
    in parallel threads.
    """

    def __init__(
        self,
        estimator: Literal["gs", "cnn", "cnn-a", "cnn-b"] = "gs",
        weights: Optional[StrPath] = None,
        kp: float = 0.85,
        ki: float = 1e-4,
        window: int = 64,
        patch: int = 3,
        rotation: Literal["sheath", "consensus"] = "sheath",
        reference: Optional[ArrayLike] = None,
    ) -> None: ...
    @property
    def frames_seen(self) -> int:
        """Frames pushed so far."""
    def push(self, frame: ArrayLike) -> Corrected:
        """Corrects the next frame ``(n_alines, depth)``."""
    def correct_stream(self, stream: ArrayLike) -> StreamResult:
        """Corrects ``(n_frames, n_alines, depth)`` frame by frame, continuing from the frames
        pushed before: corrected ``frames``, ``warps`` ``(n, n_alines)``, ``rotation`` and
        ``quality`` ``(n,)`` (NaN for the stabiliser's first frame), ``gate``."""

ModelName = Union[Literal["oct", "ivus", "oct-catheter", "classical", "classical-ivus"], str]

class Segmenter:
    """A loaded surface encoder.

    model: "classical" (path search: sheath, tissue; the default, the best on every held-out
    style), "oct" (ACE-Net: sheath, mucosa, submucosa, muscularis), "ivus" (ACE-Net:
    catheter, lumen, wall, plaque, calcium), "oct-catheter" (ACE-Net trained on the catheter
    simulator), "classical-ivus" (path search, the five IVUS objects), or a model folder
    written by ``train-acenet`` (a network, or a calibrated classical encoder from
    ``--classical``).
    """

    def __init__(self, model: ModelName = "classical") -> None: ...
    @property
    def objects(self) -> list[str]:
        """Object names, in the order of the surfaces' second axis."""
    @overload
    def segment(self, frames: ArrayLike, quality: Literal[False] = False) -> Tuple[F32, list[str]]: ...
    @overload
    def segment(self, frames: ArrayLike, quality: Literal[True]) -> Tuple[F32, list[str], F32]: ...
    def segment(self, frames: ArrayLike, quality: bool = False):  # type: ignore[misc]
        """Segments ``(n, n_alines, depth)`` or one ``(n_alines, depth)`` frame.

        Float frames are display-scaled (about [0, 1]); uint8 / uint16 are divided by 255 /
        65535. Returns surfaces float32 ``[n, n_obj, 3, n_alines]`` (upper and lower boundary
        in depth pixels, presence probability) and the object names; with ``quality=True``
        also the per-frame quality score in [0, 1] (NaN where there is no sheath and tissue
        surface to check): a low score says do not act on that frame."""

@overload
def segment(frames: ArrayLike, model: ModelName = "classical", quality: Literal[False] = False) -> Tuple[F32, list[str]]: ...
@overload
def segment(frames: ArrayLike, model: ModelName, quality: Literal[True]) -> Tuple[F32, list[str], F32]: ...
@overload
def segment(frames: ArrayLike, *, quality: Literal[True]) -> Tuple[F32, list[str], F32]: ...

class CatheterResult(TypedDict):
    image: F32
    warp_absolute: F32
    warp_relative: F32
    rotation: F32
    surfaces: F32
    objects: list[str]
    contact: npt.NDArray[np.bool_]
    pullback_m: F64
    time_s: F64
    pixel_size_m: float
    frame_period_s: float

def simulate_catheter(
    frames: int = 8,
    n_alines: int = 512,
    depth: int = 512,
    style: Literal["random", "phantom", "clean", "clinical"] = "random",
    nurd: Literal["none", "mild", "strong", "periodic", "stick-slip"] = "mild",
    seed: int = 0,
    internal_pullback: Optional[Tuple[float, float]] = None,
) -> CatheterResult:
    """Simulates a rotational OCT catheter in a lumen, with the truth: warps against the true
    beam angles and against frame 0, the group rotation, the surfaces of sheath, tissue,
    mucosa, submucosa and muscularis, the contact arc, pullback position and time.
    internal_pullback: ``(speed_m_s, texture_length_m)`` for a lens moving in a fixed sheath."""

class NurdVideoResult(TypedDict):
    raw: F32
    clean: F32
    warp: F32
    rotation: F32
    surfaces: F32
    objects: list[str]

def nurd_video(
    frames: int = 16,
    n_alines: int = 512,
    depth: int = 256,
    mode: Literal["noise", "speckle", "pullback"] = "speckle",
    seed: int = 0,
    max_shift: float = 20.0,
    max_rotation_step: float = 2.0,
) -> NurdVideoResult:
    """The NURD generator: a layered scene warped by random NURD frame by frame; ``raw``
    frames, the ``clean`` unwarped ones, the ``warp`` (raw A-line ``i`` shows position
    ``i + warp[i]``), the ``rotation`` and the surfaces."""

def read_stream(path: StrPath) -> F32:
    """Reads NPY, TIFF or DICOM as a float32 stream ``(n_frames, n_alines, depth)`` with the
    stored values."""

class Frames:
    """A stream read one frame at a time (``frames(path)``): iterating gives float32
    ``(n_alines, depth)`` frames with the values ``read_stream`` gives, one in memory at a
    time however long the file."""
    def __iter__(self) -> "Frames": ...
    def __next__(self) -> F32: ...
    def __len__(self) -> int: ...
    @property
    def frame_size(self) -> Tuple[int, int]: ...
    @property
    def position(self) -> int: ...

def frames(path: StrPath) -> Frames:
    """Opens NPY, TIFF or DICOM for reading frame by frame (see ``Frames``)."""

class DicomMeta(TypedDict):
    kind: Literal["ivoct-for-processing", "ivoct-for-presentation", "ultrasound", "other"]
    sop_class_uid: str
    modality: Optional[str]
    transfer_syntax: str
    photometric: str
    full_scale: float
    log_compressed: bool
    aline_rate_hz: Optional[float]
    aline_spacing_mm: Optional[float]
    pixel_spacing_mm: Optional[Tuple[float, float]]
    first_aline_deg: Optional[float]
    frame_times_ms: Optional[list[float]]
    pullback_rate_mm_s: Optional[float]
    seam_line_index: list[int]
    padded_alines: int
    centre: Optional[Tuple[float, float]]
    centre_confident: Optional[bool]

def read_dicom(path: StrPath, centre: Optional[Tuple[float, float]] = None) -> Tuple[F32, DicomMeta]:
    """Reads IVOCT / IVUS DICOM as a polar stream and its metadata. Cartesian frames are
    resampled around ``centre`` ``(column, row)`` when given, else around the centre found
    (``centre_confident`` says whether to trust it)."""

def write_npy(path: StrPath, array: ArrayLike, overwrite: bool = False) -> None:
    """Writes float32, uint8 or uint16 NPY; an existing file raises FileExistsError unless
    ``overwrite=True`` (then it is replaced atomically)."""

def scan_convert(
    frames: ArrayLike,
    size: int = 1024,
    depth_range: Optional[Tuple[int, int]] = None,
    probe_offset: float = 0.0,
) -> F32:
    """Polar frame(s) to Cartesian ``size x size`` image(s): A-line ``i`` at angle
    ``2 pi i / n_alines`` from 3 o'clock, clockwise on screen; ``probe_offset`` depth samples
    added to every radius."""

class ContinuumModel:
    """STRAS-like continuum model: "endoscope" or "arm" (the compliant OCT arm, with a tip
    force in N). Joints in rad / m; poses 4 x 4 homogeneous (m); Jacobians 6 x dof (linear
    rows first)."""

    def __init__(self, name: Literal["endoscope", "arm"] = "arm", tip_force: float = 0.0) -> None: ...
    @property
    def joints(self) -> list[Tuple[str, str, float, float]]:
        """``(name, kind, min, max)`` per joint."""
    @property
    def dof(self) -> int: ...
    def home(self) -> list[float]:
        """A configuration inside the limits."""
    def forward(self, q: Union[Sequence[float], npt.NDArray[np.floating]]) -> F64:
        """Tip pose, 4 x 4."""
    def jacobian(self, q: Union[Sequence[float], npt.NDArray[np.floating]]) -> F64:
        """Geometric Jacobian, 6 x dof."""
    def tip_state(self, q: Union[Sequence[float], npt.NDArray[np.floating]]) -> Tuple[F64, F64]:
        """``(pose, jacobian)`` in one evaluation."""

class ControlStep(TypedDict):
    bending: float
    speed: float
    mode: Literal["fixed", "track", "hold", "back-off", "force-limit"]
    distance_ratio: float
    contact_ratio: float
    tissue_found: bool
    quality: bool

class ContactController:
    """Contact control from segmented B-scans, one frame at a time.

    drive: "arm" or "endoscope"; law: "tracking" (the default), "thesis" (eq. 4.6 - 4.9) or
    "fixed" (hold ``fixed_bending`` rad); pixel_size_m: metres per depth sample; latency_s:
    B-scan to command latency."""

    def __init__(
        self,
        drive: Literal["arm", "endoscope"] = "arm",
        law: Literal["tracking", "thesis", "fixed"] = "tracking",
        pixel_size_m: float = 5e-6,
        latency_s: float = 1.0 / 32.0,
        fixed_bending: float = 0.5,
    ) -> None: ...
    def step(
        self,
        surfaces: Optional[ArrayLike],
        objects: Sequence[str],
        bending: float,
        axial_position: float,
        axial_sensitivity: float,
        compliance: float = 0.0,
        dt: float = 1.0 / 32.0,
        confidence: float = 1.0,
    ) -> ControlStep:
        """One step from one frame's surfaces ``(n_obj, 3, n_alines)`` (a "sheath" and a
        "tissue" object are read; None when the segmentation failed: the controller holds,
        then backs off) and the robot's state; the command always lies inside ``limits``."""
    def reset(self) -> None:
        """Forgets the controller's and the tactile filter's state."""
    @property
    def limits(self) -> Tuple[float, float, float]:
        """``(min_bending, max_bending, max_speed)``."""

class Pipeline:
    """The live loop: frames -> NURD correction -> segmentation -> tactile state -> contact
    controller -> robot, on its own threads (docs/pipeline.md).

    source: "sim" (the closed-loop simulator with the catheter's motor NURD, in lock step) or
    a stream file / recording folder to replay (commands to a dry-run robot); controller: a
    name of oct_control::spec ("tracking", "thesis", "fixed:39", ...); frames: to simulate
    (650) or at most to replay; rate: Hz (the controller's own for the simulator; a replay is
    paced at it when given); segment: "raw" (the default) or "corrected"; tissue_speed mm/s,
    tissue_range mm, tissue_modulus kPa: the simulated phantom (the thesis' Table 4.2
    condition by default); record: a new folder for the session's recording."""

    def __init__(
        self,
        source: str = "sim",
        controller: str = "tracking",
        frames: Optional[int] = None,
        rate: Optional[float] = None,
        segment: Literal["raw", "corrected"] = "raw",
        stabilise: bool = True,
        tissue_speed: float = 3.6,
        tissue_range: float = 12.0,
        tissue_modulus: float = 26.25,
        seed: int = 1,
        record: Optional[Union[str, PathLike[str]]] = None,
    ) -> None: ...
    def run(self, on_frame: Optional[Callable[[Dict[str, Any]], Any]] = None) -> Dict[str, Any]:
        """Runs the session once (GIL released; taken back for each callback, which gets one
        frame's record: outcome, quality, tactile, robot, command, timings, truth) and returns
        the summary (frames, fps, latencies in ms, control metrics). A callback's exception
        is raised here after the run."""
