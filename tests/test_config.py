"""The configuration: TOML files onto the dataclasses and back, the messages bad input gets,
flags from the same fields, and the generated reference."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from tests.helpers import EXAMPLES
from twistcap.cli import build_parser, main
from twistcap.config import (
    ConfigError,
    DemoConfig,
    TrackConfig,
    load_config,
    load_toml,
    starter_config,
    to_toml,
)
from twistcap.options import DOC, WHY, is_option


def _write(tmp_path: Path, text: str) -> Path:
    """A configuration file beside a copy of the studio example's calibration."""
    (tmp_path / "cameras.json").write_text((EXAMPLES / "studio" / "cameras.json").read_text())
    path = tmp_path / "cfg.toml"
    path.write_text(text)
    return path


MINIMAL = """\
[calibration]
file = "cameras.json"

[initial_pose]
pose = "rest"

[input]
kind = "masks"
[input.cameras.cam00]
masks = "masks/*.png"
"""


def _line_of(text: str, needle: str) -> int:
    return 1 + next(i for i, line in enumerate(text.splitlines()) if needle in line)


def test_the_examples_load_and_their_resolved_form_loads_back_the_same(tmp_path):
    for example in ("studio", "pose2sim-demo"):
        cfg = load_config(EXAMPLES / example / "track.toml")
        again = tmp_path / f"{example}.toml"
        again.write_text(to_toml(cfg))
        assert load_config(again) == cfg
        assert Path(cfg.calibration.file).is_absolute()
    demo = DemoConfig()
    (tmp_path / "demo.toml").write_text(to_toml(demo))
    assert load_toml(tmp_path / "demo.toml", DemoConfig) == demo
    cfg = load_config(EXAMPLES / "studio" / "track.toml")
    assert cfg.input.cameras["cam03"].masks == str(EXAMPLES.resolve() / "studio/masks/cam03/*.png")
    assert cfg.preparation.fit_lengths == "off" and cfg.tracking.max_rounds == 15  # a default


def test_an_unknown_key_names_the_file_the_line_and_the_closest_key(tmp_path):
    text = MINIMAL + "[tracking]\nmax_round = 3\n"
    path = _write(tmp_path, text)
    line = _line_of(text, "max_round")
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(e.value) == (
        f"{path}:{line}: [tracking] max_round: unknown key; did you mean 'max_rounds'?"
    )
    path.write_text(MINIMAL.replace("[input]\n", "[input]\nstrid = 2\n"))
    with pytest.raises(
        ConfigError, match=r":\d+: \[input\] strid: unknown key; did you mean 'stride'"
    ):
        load_config(path)
    path.write_text(MINIMAL + "[trackin]\n")
    with pytest.raises(ConfigError, match=r"trackin: unknown key; did you mean 'tracking'\?"):
        load_config(path)


def test_a_wrong_type_names_the_expected_type_and_the_line(tmp_path):
    cases = (
        ("[tracking]\nmax_rounds = \"many\"\n", "[tracking] max_rounds: must be a whole number, got 'many'"),
        ("[preparation]\nfit_girth = 1\n", "[preparation] fit_girth: must be true or false, got 1"),
        ("[preparation]\ncontour_offset_px = true\n",
         "[preparation] contour_offset_px: must be a number or 'auto', got True"),
        ("[preparation]\nrefine_cameras = \"sometimes\"\n",
         "[preparation] refine_cameras: must be one of 'auto', 'always', 'never', got 'sometimes'"),
        ("[tracking]\nmax_rounds = 1.5\n", "[tracking] max_rounds: must be a whole number, got 1.5"),
    )  # fmt: skip
    for extra, message in cases:
        text = MINIMAL + extra
        path = _write(tmp_path, text)
        line = _line_of(text, extra.split("\n")[1].split(" ")[0])
        with pytest.raises(ConfigError) as e:
            load_config(path)
        assert str(e.value) == f"{path}:{line}: {message}"


def test_a_missing_required_key_is_named(tmp_path):
    text = MINIMAL.replace('kind = "masks"\n', "")
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(e.value) == f"{path}:{_line_of(text, '[input]')}: [input] kind: missing (required)"
    path.write_text(MINIMAL.replace('[calibration]\nfile = "cameras.json"\n', ""))
    with pytest.raises(ConfigError, match=r"cfg.toml: calibration: missing \(required\)"):
        load_config(path)


def test_values_a_section_refuses_name_their_line(tmp_path):
    cases = (
        ("[tracking]\nmax_rounds = 0\n", "max_rounds", "[tracking] max_rounds: must be at least 1, got 0"),
        ("[tracking]\ncues = \"both\"\n", "cues",
         "[tracking] cues: = 'both' needs keypoints: input kind 'segment', or 'keypoints' files in "
         "every [input.cameras.<name>]"),
        ("[preparation]\nfit_frames = -2\n", "fit_frames",
         "[preparation] fit_frames: must be at least 1, got -2"),
    )  # fmt: skip
    for extra, key, message in cases:
        text = MINIMAL + extra
        path = _write(tmp_path, text)
        with pytest.raises(ConfigError) as e:
            load_config(path)
        assert str(e.value) == f"{path}:{_line_of(text, key)}: {message}"
    text = MINIMAL.replace('pose = "rest"', 'pose = "auto"')
    with pytest.raises(ConfigError, match=r"\[initial_pose\] pose: = 'auto' needs keypoints"):
        load_config(_write(tmp_path, text))
    text = MINIMAL.replace('masks = "masks/*.png"', 'video = "v.mp4"')
    with pytest.raises(ConfigError, match=r"\[input.cameras.cam00\] video: 'v.mp4': no such file"):
        load_config(_write(tmp_path, text))
    text = MINIMAL.replace('masks = "masks/*.png"', 'video = "frames/%04d.png"')
    with pytest.raises(
        ConfigError, match=r"\[input.cameras.cam00\] masks: is needed for input kind"
    ):
        load_config(_write(tmp_path, text))


def test_files_that_are_not_configurations(tmp_path):
    with pytest.raises(ConfigError, match="configuration file not found"):
        load_config(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="a folder, not a configuration file"):
        load_config(tmp_path)
    (tmp_path / "bad.toml").write_text("[calibration\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(tmp_path / "bad.toml")
    text = MINIMAL.replace('file = "cameras.json"', 'file = "camera.json"')
    with pytest.raises(ConfigError, match=r":2: \[calibration\] file: 'camera.json': no such file"):
        load_config(_write(tmp_path, text))


def test_every_option_says_what_it_does_and_why():
    from twistcap.config.reference import count_options
    from twistcap.options import field_types

    sections = {**field_types(TrackConfig), **field_types(DemoConfig)}
    for name, cls in sections.items():
        for f in dataclasses.fields(cls):
            if is_option(f):
                assert f.metadata[DOC].strip() and f.metadata[WHY].strip(), (name, f.name)
    # every section of both commands, each counted once (the camera table included)
    assert count_options(TrackConfig, DemoConfig) == sum(
        sum(is_option(f) for f in dataclasses.fields(c))
        for c in {*sections.values(), field_types(sections["input"])["cameras"].__args__[1]}
    )


def test_the_reference_page_is_the_generated_one():
    """docs/configuration.md is what `twistcap config reference` writes: regenerate it with
    `twistcap config reference > docs/configuration.md` when this fails."""
    from twistcap.config.reference import reference_markdown

    page = Path(__file__).parents[1] / "docs" / "configuration.md"
    assert page.read_text() == reference_markdown()


def test_flags_come_from_the_fields(tmp_path, capsys):
    from twistcap.config.flags import apply_flags

    parser = build_parser()
    args = parser.parse_args(["demo", "--max-rounds", "9", "--no-tangent-planes",
                              "--contour-offset-px", "0", "--models", "ball",
                              "--refine-cameras", "always", "--keypoints", "2.5"])  # fmt: skip
    cfg = apply_flags(DemoConfig(), args)
    assert cfg.tracking.max_rounds == 9 and cfg.tracking.tangent_planes is False
    assert cfg.preparation.contour_offset_px == 0.0 and cfg.preparation.refine_cameras == "always"
    assert cfg.studio.models == ("ball",) and cfg.studio.keypoints == 2.5
    # flags left out change nothing
    assert apply_flags(DemoConfig(), parser.parse_args(["demo"])) == DemoConfig()
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    help_text = re.sub(r"\s+", " ", capsys.readouterr().out)
    for name in ("--fit-lengths {auto,keypoints,silhouettes,off}", "--fit-girth, --no-fit-girth",
                 "rotations for 600) (default: 90)", "--workers WORKERS"):  # fmt: skip
        assert name in help_text, name
    # a value a section refuses names the flag
    assert main(["demo", "--out", str(tmp_path), "--max-rounds", "0"]) == 2
    assert "error: --max-rounds: must be at least 1, got 0" in capsys.readouterr().err
    assert main(["demo", "--out", str(tmp_path), "--models", "ball,ball"]) == 2
    assert "--models: must name 'ball' and/or 'revolute3' once" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo", "--models", "ball,hinge"])
    assert (
        "expected a list, each 'ball' or 'revolute3', got 'ball,hinge'" in capsys.readouterr().err
    )
    assert main(["demo", "--out", str(tmp_path), "--noise", "mask_px=abc"]) == 2
    assert "--noise: noise option 'mask_px': expected an integer" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["demo", "--max-rounds", "many"])
    assert "expected a whole number, got 'many'" in capsys.readouterr().err


def test_config_init_show_and_reference_commands(tmp_path, capsys):
    assert main(["config", "init", str(tmp_path)]) == 0
    written = tmp_path / "track.toml"
    assert written.read_text() == starter_config()
    assert main(["config", "init", str(tmp_path)]) == 2  # not over an existing file
    capsys.readouterr()
    with pytest.raises(ConfigError, match=r"\[calibration\] file: 'calibration.toml': no such"):
        load_config(written)
    for name in ("calibration.toml", "cam1.mp4", "cam2.mp4", "cam3.mp4", "cam4.mp4"):
        (tmp_path / name).write_text("")
    cfg = load_config(written)
    assert cfg.input.kind == "segment" and sorted(cfg.input.cameras) == [
        "cam1",
        "cam2",
        "cam3",
        "cam4",
    ]
    assert cfg.preparation == type(cfg.preparation)() and cfg.tracking == type(cfg.tracking)()
    assert main(["config", "show", str(written)]) == 0
    shown = tmp_path / "shown.toml"
    shown.write_text(capsys.readouterr().out)
    assert load_config(shown) == cfg
    assert main(["config", "reference"]) == 0
    assert capsys.readouterr().out.startswith("# Configuration reference")


def test_a_misspelt_table_names_its_header_line(tmp_path):
    text = MINIMAL.replace("[input.cameras.cam00]", "[input.camera.cam00]")
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(path)
    line = _line_of(text, "[input.camera.cam00]")
    assert str(e.value) == f"{path}:{line}: [input] camera: unknown key; did you mean 'cameras'?"
    (tmp_path / "latin.toml").write_bytes(
        '[calibration]\nfile = "caméras.json"\n'.encode("latin-1")
    )
    with pytest.raises(ConfigError, match=r"latin\.toml: not UTF-8 text"):
        load_config(tmp_path / "latin.toml")


def test_any_path_survives_the_resolved_configuration(tmp_path):
    """Paths with spaces, accents, quotes and characters beyond the basic plane are written as
    TOML strings that read back the same."""
    folder = tmp_path / 'a "dir" é 🎥'
    folder.mkdir()
    path = _write(folder, MINIMAL)
    cfg = load_config(path)
    again = folder / "again.toml"
    again.write_text(to_toml(cfg), encoding="utf-8")
    assert load_config(again) == cfg and "🎥" in cfg.calibration.file


def test_differences_name_what_a_resume_would_change():
    from twistcap.config import differences, to_dict

    track = load_config(EXAMPLES / "studio" / "track.toml")
    changed = dataclasses.replace(track, tracking=dataclasses.replace(track.tracking, max_rounds=9))
    assert differences(to_dict(track), to_dict(changed), TrackConfig) == [
        "tracking.max_rounds: 15 -> 9"
    ]
    # what a resume may change is left out; a camera added or removed is named
    cams = dict(track.input.cameras)
    del cams["cam07"]
    other = dataclasses.replace(track, input=dataclasses.replace(track.input, end=3, cameras=cams))
    assert differences(to_dict(track), to_dict(other), TrackConfig) == [
        "input.cameras.cam07: removed"
    ]
    # another command's configuration: its sections are named, no traceback
    diff = differences(to_dict(DemoConfig()), to_dict(track), TrackConfig)
    assert "calibration: (none) -> (a table)" in diff and "studio: (a table) -> (none)" in diff


def test_the_demo_refuses_a_model_twice_and_names_its_keypoints():
    with pytest.raises(ValueError, match="must name 'ball' and/or 'revolute3' once"):
        DemoConfig(studio=dataclasses.replace(DemoConfig().studio, models=("ball", "ball")))
    with pytest.raises(ValueError, match=r"needs keypoints: \[studio\] keypoints = <noise px>"):
        DemoConfig(tracking=dataclasses.replace(DemoConfig().tracking, cues="both"))
    # the sections check their types also when built in Python
    from twistcap.run.tracking import RunOptions

    with pytest.raises(ValueError, match="overlay_video must be true or false, got 'no'"):
        RunOptions(overlay_video="no")
