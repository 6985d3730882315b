"""Run the Khronos glTF validator (npm package ``gltf-validator``) on a file from Python.

The validator is found in ``tests/exporters/node_modules`` (``npm install`` in this folder, see its
package.json), in ``$VARIMO_GLTF_VALIDATOR`` (a path to the package folder) or in the global npm
root. :func:`validator_or_skip` skips the calling test, with the reason, when node or the package
is not there.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

# A tiny node program: validate the file named by argv[2], print the JSON report on stdout.
_SCRIPT = r"""
const fs = require('fs');
const path = require('path');
const validator = require(process.argv[1]);
const file = process.argv[2];
const data = new Uint8Array(fs.readFileSync(file));
validator.validateBytes(data, {
  uri: path.basename(file),
  maxIssues: 0,
  externalResourceFunction: (uri) => new Promise((resolve, reject) => {
    fs.readFile(path.join(path.dirname(file), decodeURIComponent(uri)), (err, d) =>
      err ? reject(err.toString()) : resolve(new Uint8Array(d)));
  }),
}).then((report) => {
  console.log(JSON.stringify(report));
}, (error) => {
  console.error(String(error));
  process.exit(2);
});
"""


def _candidates() -> list[Path]:
    out = []
    env = os.environ.get("VARIMO_GLTF_VALIDATOR")
    if env:
        out.append(Path(env))
    out.append(HERE / "node_modules" / "gltf-validator")
    npm = shutil.which("npm")
    if npm:
        try:
            root = subprocess.run([npm, "root", "-g"], capture_output=True, text=True,
                                  timeout=30).stdout.strip()
            if root:
                out.append(Path(root) / "gltf-validator")
        except (OSError, subprocess.TimeoutExpired):
            pass
    return out


def find_validator() -> tuple[str, Path] | tuple[None, str]:
    """(node executable, validator package folder), or (None, why not)."""
    node = shutil.which("node")
    if node is None:
        return None, "node is not installed (apt-get install nodejs)"
    for c in _candidates():
        if (c / "package.json").exists():
            return node, c
    return None, ("the npm package gltf-validator is not installed "
                  "(run `npm install` in tests/exporters)")


def validator_or_skip() -> tuple[str, Path]:
    node, where = find_validator()
    if node is None:
        pytest.skip(f"Khronos glTF validator unavailable: {where}")
    return node, where


def validate(path: str | Path) -> dict:
    """The validator's JSON report for ``path`` (skips the test when the validator is absent)."""
    node, package = validator_or_skip()
    r = subprocess.run([node, "-e", _SCRIPT, str(package), str(path)], capture_output=True,
                       text=True, timeout=120)
    if r.returncode != 0:
        raise RuntimeError(f"gltf-validator failed on {path}: {r.stderr.strip()}")
    return json.loads(r.stdout)


def issues(report: dict) -> list[str]:
    """Every message of the report, one line each ("severity code pointer: message")."""
    names = {0: "error", 1: "warning", 2: "info", 3: "hint"}
    return [f"{names.get(m['severity'], m['severity'])} {m['code']} {m.get('pointer', '')}: "
            f"{m['message']}" for m in report["issues"]["messages"]]
