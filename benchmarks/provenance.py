"""What every benchmark result records about where it ran, and its atomic JSON write."""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

from mjxevo.store.files import atomic_write


def card() -> str:
    """The GPU's name (nvidia-smi), or "cpu"."""
    try:
        return subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True, text=True, timeout=20).stdout.strip() or "cpu"
    except (OSError, subprocess.SubprocessError):
        return "cpu"


def version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def warp_version() -> str | None:
    """warp-lang's version, or None where it is not installed (MuJoCo Warp's runtime)."""
    return version("warp-lang")


def provenance() -> dict:
    """Command, card, package versions and host of this process, for a result's JSON."""
    return {"command": " ".join(sys.argv), "card": card(), "jax": version("jax"), "mujoco": version("mujoco"),
            "warp": warp_version(), "host": platform.node(), "host_cpus": os.cpu_count()}


def write_json(path: str | Path, result: dict) -> None:
    atomic_write(path, json.dumps(result, indent=1))
