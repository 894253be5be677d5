"""The typed configuration: one frozen dataclass per concern, shared by ``twistcap track`` (a
TOML file, :class:`TrackConfig`) and ``twistcap demo`` (flags, :class:`DemoConfig`). Defaults
and checks are written here once; :mod:`twistcap.config.toml` and :mod:`twistcap.config.flags`
read them, :mod:`twistcap.config.reference` documents them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from twistcap.keypoints.people import SEARCH_EVERY
from twistcap.options import Checked, OptionError, option
from twistcap.prepare.options import PrepareOptions
from twistcap.run.options import RunOptions
from twistcap.track.icp import IcpOptions

NEEDS_KEYPOINTS = (
    "needs keypoints: input kind 'segment', or 'keypoints' files in every [input.cameras.<name>]"
)
NEEDS_SIMULATED_KEYPOINTS = "needs keypoints: [studio] keypoints = <noise px> (--keypoints PX)"


@dataclass(frozen=True, kw_only=True)
class Calibration(Checked):
    """The cameras."""

    file: str = option(
        doc="the calibration: OpenCV-style JSON, a Qualisys .qca.txt, a Pose2Sim/Anipose TOML or "
        "an EasyMocap folder (intri.yml, extri.yml); the format is found from the file; its "
        "camera names tie it to [input.cameras]",
        why="your cameras",
        path="file",
    )


@dataclass(frozen=True, kw_only=True)
class Model(Checked):
    """The body model."""

    file: str = option(
        "",
        doc="a body model file (docs/file-formats.md) instead of the default human, e.g. the "
        "prepared/body.json of an earlier run",
        why="your own body model, or a subject fitted once",
        path="file",
    )
    kind: Literal["ball", "revolute3"] = option(
        "ball",
        doc="'ball': ball joints in exponential coordinates; 'revolute3': each ball joint as "
        "three concatenated revolute joints",
        why="paper: revolute3 is the paper's comparison",
    )


@dataclass(frozen=True, kw_only=True)
class InitialPose(Checked):
    """The pose of the first frame."""

    pose: str = option(
        "auto",
        doc="'auto': from the first frames' triangulated keypoints; 'rest' or 't': the model's "
        "rest pose or T-pose; or a pose JSON file (docs/file-formats.md)",
        why="recordings without keypoints need a pose to start from",
        path="file",
        keywords=("auto", "rest", "t"),
    )


@dataclass(frozen=True, kw_only=True)
class CameraInput(Checked):
    """One camera's input (a table ``[input.cameras.<name>]``)."""

    masks: str = option(
        "",
        doc="input kind 'masks': a glob of silhouette images (natural order: f_9 before f_10; "
        "white = person)",
        why="silhouettes made by another tool",
        path="glob",
    )
    video: str = option(
        "",
        doc="input kinds 'video' and 'segment': the camera's video (or an OpenCV image "
        "sequence such as frames/%06d.png)",
        why="your recording",
        path="file",
    )
    background: str = option(
        "median",
        doc="input kind 'video': an image of the empty scene, 'median' (learnt from the video) "
        "or 'mog2' (OpenCV's subtractor)",
        why="a static camera with or without a picture of the empty scene",
        path="file",
        keywords=("median", "mog2"),
    )
    keypoints: str = option(
        "",
        doc="a glob of OpenPose JSON files (BODY_25) whose keypoints join the silhouettes; "
        "give it for every camera or none",
        why="another keypoint detector than MediaPipe",
        path="glob",
    )


@dataclass(frozen=True, kw_only=True)
class Input(Checked):
    """The recording."""

    kind: Literal["masks", "video", "segment"] = option(
        doc="'masks': silhouette images; 'video': videos with a background; 'segment': videos "
        "in which MediaPipe segments the person and finds 33 landmarks (the video extra)",
        why="what your recording is",
    )
    cameras: dict[str, CameraInput] = option(
        doc="one table per camera of the calibration, [input.cameras.<name>]",
        why="your cameras' files",
    )
    fps: float = option(60.0, doc="frames per second of the input", why="your cameras' rate")
    first: int = option(0, doc="the first frame tracked", why="a trial or part of a session")
    end: int = option(
        0,
        doc="the frame after the last one tracked (0: to the last)",
        why="a trial or part of a session",
        resume_may_change=True,
    )
    stride: int = option(1, doc="track every n-th frame", why="speed on high-rate cameras")
    lengths: Literal["error", "shortest"] = option(
        "error",
        doc="cameras with different frame counts: an error, or track the frames they all have",
        why="cameras that stopped recording at different times",
    )
    threshold: float = option(
        25.0,
        doc="input kind 'video': colour distance (0-255) from the background that counts as "
        "the person",
        why="your scene's contrast and lighting",
    )
    cache: str = option(
        "",
        doc="input kind 'segment': where masks and landmarks are cached ('' = <out>/detections): "
        "a rerun with the same cache skips the segmentation",
        why="a cache shared by several runs of one recording",
        path="glob",
        resume_may_change=True,
    )

    subject: Literal["likely", "largest", "centre", "alone"] | int | tuple[float, ...] = option(
        "likely",
        doc="input kind 'segment': who the subject is among the people found in every "
        f"{SEARCH_EVERY}th frame, the others painted over and not matched: 'likely' (the "
        "person in the most views through the most frames, nearest the capture centre), "
        "'largest' (the largest in the images), 'centre' or [x, y] (the person nearest to the "
        "capture centre or to that floor point in metres, among those placed at the first "
        "frame anyone is), an id of "
        "`twistcap people`'s listing, or 'alone' (no search: the segmentation holds the most "
        "prominent person)",
        why="a recording with other people in it, or one without (faster)",
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.cameras:
            raise OptionError("cameras", "needs a table [input.cameras.<name>] per camera")
        s = self.subject
        if isinstance(s, tuple) and len(s) != 2:
            raise OptionError("subject", f"a floor point is [x, y] in metres, got {list(s)}")
        if isinstance(s, int) and s < 1:
            raise OptionError("subject", f"a person's id is 1 or more, got {s}")
        if self.kind != "segment" and s != "likely":
            raise OptionError("subject", f"is chosen for input kind 'segment', not {self.kind!r}")
        need = {"masks": "masks"}.get(self.kind, "video")
        for name, cam in self.cameras.items():
            if not getattr(cam, need):
                raise OptionError(
                    f"cameras.{name}.{need}", f"is needed for input kind {self.kind!r}"
                )
        with_kp = {c for c, v in self.cameras.items() if v.keypoints}
        if with_kp and with_kp != set(self.cameras):
            raise OptionError(
                "cameras", f"keypoint files are given for {sorted(with_kp)} but not for "
                f"{sorted(set(self.cameras) - with_kp)}; give them for every camera or none",
            )  # fmt: skip
        checks = (("fps", self.fps > 0, "must be > 0"), ("first", self.first >= 0, "must be >= 0"),
                  ("end", self.end == 0 or self.end > self.first, "must be 0 or after first"),
                  ("stride", self.stride >= 1, "must be >= 1"),
                  ("threshold", self.threshold >= 0, "must be >= 0"))  # fmt: skip
        for key, ok, detail in checks:
            if not ok:
                raise OptionError(key, f"{detail}, got {getattr(self, key)!r}")

    @property
    def has_keypoints(self) -> bool:
        return self.kind == "segment" or any(c.keypoints for c in self.cameras.values())


@dataclass(frozen=True, kw_only=True)
class Truth(Checked):
    """Ground truth to measure against."""

    joints: str = option(
        "",
        doc="true joint centres, in joints.csv's format (frame,joint,x,y,z; metres)",
        why="validating against a marker system, or the studio's truth",
        path="file",
    )


def _keypoint_checks(has_keypoints: bool, prep: PrepareOptions, tracking: IcpOptions,
                     pose: str = "", needs: str = NEEDS_KEYPOINTS) -> None:  # fmt: skip
    """What needs keypoints when the input has none (``needs``: how to give some)."""
    if has_keypoints:
        return
    if tracking.cues in ("keypoints", "both"):
        raise OptionError("tracking.cues", f"= {tracking.cues!r} {needs}")
    if prep.fit_lengths == "keypoints":
        raise OptionError("preparation.fit_lengths", f"= 'keypoints' {needs}")
    if pose == "auto":
        raise OptionError("initial_pose.pose", f"= 'auto' {needs}; or 'rest', 't' or a pose file")


@dataclass(frozen=True, kw_only=True)
class TrackConfig:
    """``twistcap track``: a recording and how to track it."""

    calibration: Calibration
    model: Model = field(default_factory=Model)
    initial_pose: InitialPose = field(default_factory=InitialPose)
    input: Input
    truth: Truth = field(default_factory=Truth)
    preparation: PrepareOptions = field(default_factory=PrepareOptions)
    tracking: IcpOptions = field(default_factory=IcpOptions)
    run: RunOptions = field(default_factory=RunOptions)

    def __post_init__(self) -> None:
        _keypoint_checks(self.input.has_keypoints, self.preparation, self.tracking,
                         self.initial_pose.pose)  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class Studio(Checked):
    """``twistcap demo``'s synthetic studio: what is rendered and tracked."""

    motion: str = option(
        "",
        doc="a BVH file with CMU-style joint names instead of the embedded CMU clip 131_01 "
        "(the motion named 'clip' in motions)",
        why="your own motion capture to test against",
        path="file",
    )
    motions: tuple[str, ...] = option(
        ("clip", "fast_arm_rotations"),
        doc="the motions tracked: 'clip' (the BVH clip), 'fast_arm_rotations', the generated "
        "stress motions 'turn', 'crouch', 'arms_crossing', 'jumping_jacks', 'hop', 'kick', "
        "'hands_on_torso', or 'stress' for all of them",
        why="the weakness you are testing",
    )
    frames: int | Literal["all"] = option(
        90,
        doc="frames per motion, at most the motion's own ('all': each motion whole, the arm "
        "rotations for 600)",
        why="a quick check or a long test",
        resume_may_change=True,
    )
    cameras: int = option(8, doc="cameras on the studio ring", why="how many views you have")
    surface: Literal["clothed", "model"] = option(
        "clothed",
        doc="what the studio renders: 'clothed', the full mesh (13,380 vertices) with soft "
        "tissue that lags and wobbles and clothing of varying thickness, while the tracker "
        "fits the decimated model; 'model', the decimated model itself, so that the true pose "
        "explains every pixel (for testing the solver)",
        why="how much the studio's figures flatter the tracker",
    )
    noise: str = option(
        "",
        doc="a named noise ('erosion', 'dilation', 'blobs_holes', 'calibration', 'body_model') "
        "or levels such as 'mask_px=2,blobs=3' ('': clean); docs/tracking.md lists them",
        why="how the tracker degrades with imperfect input",
    )
    keypoints: float | Literal["off"] = option(
        "off",
        doc="add a simulated 2D keypoint detector with this Gaussian pixel noise ('off': "
        "silhouettes only)",
        why="keypoints as a second cue",
    )
    models: tuple[Literal["ball", "revolute3"], ...] = option(
        ("ball", "revolute3"),
        doc="the models that track each motion, 'ball' and/or 'revolute3'",
        why="paper: ball joints against three revolute joints",
    )
    workers: int = option(
        2,
        doc="processes that work in parallel (the motions' preparations, then the models' "
        "tracking), each with its share of the cores",
        why="the cores and memory of your machine",
        resume_may_change=True,
    )

    def __post_init__(self) -> None:
        from twistcap.synth.noise import NoiseSpec
        from twistcap.synth.stress import ARMS, CLIP, STRESS, STRESS_SET

        super().__post_init__()
        if (self.frames != "all" and self.frames < 1) or self.cameras < 1:
            key = "cameras" if self.cameras < 1 else "frames"
            raise OptionError(key, f"must be at least 1, got {getattr(self, key)}")
        known = (CLIP, ARMS, *STRESS, STRESS_SET)
        unknown = [m for m in self.motions if m not in known]
        if unknown or not self.motions or len(set(self.motions)) < len(self.motions):
            raise OptionError("motions", f"must name motions of {list(known)} once each, got "
                              f"{list(self.motions)}")  # fmt: skip
        if self.keypoints != "off" and not float(self.keypoints) >= 0:
            raise OptionError("keypoints", f"must be 'off' or >= 0 px, got {self.keypoints}")
        if not self.models or len(set(self.models)) < len(self.models):
            raise OptionError(
                "models", f"must name 'ball' and/or 'revolute3' once, got {self.models}"
            )
        if self.workers < 1:
            raise OptionError("workers", f"must be at least 1, got {self.workers}")
        try:
            if self.noise:
                NoiseSpec.parse(self.noise)
        except ValueError as e:
            raise OptionError("noise", str(e)) from None


@dataclass(frozen=True, kw_only=True)
class DemoConfig:
    """``twistcap demo``: the studio and how to track it."""

    studio: Studio = field(default_factory=Studio)
    preparation: PrepareOptions = field(default_factory=PrepareOptions)
    tracking: IcpOptions = field(default_factory=IcpOptions)
    run: RunOptions = field(default_factory=RunOptions)

    def __post_init__(self) -> None:
        _keypoint_checks(self.studio.keypoints != "off", self.preparation, self.tracking,
                         needs=NEEDS_SIMULATED_KEYPOINTS)  # fmt: skip
