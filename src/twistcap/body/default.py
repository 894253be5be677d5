"""The default human shipped with the package (converted from the MakeHuman CC0 assets by
``tools/convert_makehuman.py``; licence in ``data/LICENSE.default_human.md``)."""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

from twistcap.body.model import BodyModel
from twistcap.body.model_file import load_model

DEFAULT_MODEL_PATH = Path(str(resources.files("twistcap") / "data" / "default_human.json"))


@lru_cache(maxsize=4)
def load_default_human(mesh: str = "decimated") -> BodyModel:
    """The default human: 16 joints (root, 7 ball, 4 saddle, 4 revolute; 39 DoF), with the
    ``"decimated"`` (about 4,000 vertices, for speed) or ``"full"`` (13,380 vertices) mesh.
    Loads offline from the package; cached, so repeated calls are free."""
    return load_model(DEFAULT_MODEL_PATH, mesh=mesh)
