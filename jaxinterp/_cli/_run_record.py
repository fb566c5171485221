"""The record a command-line run keeps in its output folder: what it read, and what it wrote.

A run writing into a folder `out` keeps there a manifest, `.jaxinterp-run.json`:

    {"format": "jaxinterp-run/2",
     "identity": {the options, "options_sha256", and per input {"file", "sha256"}},
     "runs": [the token of every run that wrote here],
     "written": {file name: sha256 of the content written},
     "complete": true once the run has finished}

Every file is first written complete into the run's own temporary folder `out/.jaxinterp-tmp-
TOKEN` (recorded in the manifest before it is made), its content hash recorded in the manifest,
and only then renamed into `out`. The manifest itself is rewritten atomically in `out`
(`jaxinterp.inputs._atomic`: a temporary file `..jaxinterp-run.json.HEX.tmp`, then renamed). So:

- a run that is killed leaves complete files in `out` (and at most its temporary folder);
- `--resume` keeps exactly the files whose content is the one recorded, after checking that the
  inputs (by content hash) and the options are those of the recorded run, and says which differ;
- `--force` deletes only files that the manifest records with their current content (and never
  an input), the temporary folders of recorded runs and the manifest's own temporary files; a
  file the tool cannot prove it wrote is left alone.

JSON files are written as strict JSON (`strict_json`): no `NaN` or `Infinity`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import pathlib
import secrets
import shutil
from collections.abc import Iterator, Sequence
from typing import Any

MANIFEST = ".jaxinterp-run.json"
FORMAT = "jaxinterp-run/2"
TEMP_PREFIX = ".jaxinterp-tmp-"


def sha256_file(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def json_safe(obj: Any) -> Any:
    """`obj` with every float that is not finite replaced by `None` (for strict JSON)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def strict_json(obj: Any) -> str:
    """`obj` as strict JSON text (NaN and Inf as `null`; the caller says why next to it)."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False) + "\n"


def identity(options: dict[str, Any], inputs: dict[str, pathlib.Path]) -> dict[str, Any]:
    """What a resumed run must share with the run it finishes: the options, their hash, and the
    content hash of every input."""
    text = json.dumps(options, sort_keys=True, allow_nan=False)
    ident = dict(options)
    ident["options_sha256"] = hashlib.sha256(text.encode()).hexdigest()
    for role, path in inputs.items():
        ident[role] = {"file": str(path), "sha256": sha256_file(path)}
    return ident


def differences(recorded: dict[str, Any], mine: dict[str, Any]) -> list[str]:
    """Readable differences between a recorded identity and this run's (empty when equal)."""
    out = []
    for k, v in mine.items():
        old = recorded.get(k)
        if k == "options_sha256" or old == v:
            continue
        if isinstance(v, dict) and "sha256" in v:
            was = old if isinstance(old, dict) else {}
            out.append(
                f"the {k}'s content differs (sha256 {str(was.get('sha256'))[:12]}… of"
                f" {was.get('file')!s} in the run's manifest, {v['sha256'][:12]}… of {v['file']}"
                " now)"
            )
        elif k == "t":
            out.append("the frame times")
        else:
            out.append(f"{k} {old!r} -> {v!r}")
    return out


def read_manifest(out: pathlib.Path) -> dict[str, Any] | None:
    """The manifest in `out` when it is one of this format, else `None`."""
    try:
        data = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    ok = (
        isinstance(data, dict)
        and data.get("format") == FORMAT
        and isinstance(data.get("identity"), dict)
        and isinstance(data.get("written"), dict)
        and isinstance(data.get("runs"), list)
    )
    return data if ok else None


def _same_as_any(path: pathlib.Path, others: Sequence[pathlib.Path]) -> bool:
    for other in others:
        try:
            if os.path.samefile(path, other):
                return True
        except OSError:
            continue
    return False


def _plain_name(name: Any) -> bool:
    return isinstance(name, str) and name not in ("", ".", "..") and "/" not in name


def recorded_files(out: pathlib.Path, manifest: dict[str, Any]) -> dict[str, str]:
    """The files of `out` that the manifest records with their current content: `{name: sha}`."""
    found = {}
    for name, sha in manifest["written"].items():
        p = out / name
        if _plain_name(name) and p.is_file() and not p.is_symlink() and sha256_file(p) == sha:
            found[name] = sha
    return found


def remove_temp_folders(out: pathlib.Path, manifest: dict[str, Any] | None, inputs) -> list[str]:
    """Delete the temporary folders of the runs that the manifest records, and the temporary
    files of the manifest itself (`..jaxinterp-run.json.HEX.tmp`, left by a run killed while it
    wrote the manifest); never an input. Returns their names."""
    from ..inputs._atomic import is_temp_of  # deferred: `--help` imports no mesh code

    removed = []
    if manifest is not None:
        for p in out.iterdir():
            if is_temp_of(p.name, MANIFEST) and p.is_file() and not p.is_symlink():
                if not _same_as_any(p, inputs):
                    p.unlink()
                    removed.append(p.name)
    for token in (manifest or {}).get("runs", []):
        if not (isinstance(token, str) and token.isalnum()):
            continue
        d = out / f"{TEMP_PREFIX}{token}"
        if not d.is_dir() or d.is_symlink():
            continue
        if any(_same_as_any(p, inputs) for p in d.rglob("*")):
            continue
        shutil.rmtree(d)
        removed.append(d.name)
    return removed


def remove_recorded(out: pathlib.Path, manifest: dict[str, Any] | None, inputs) -> list[str]:
    """`--force`: delete the files the manifest records with their current content, except
    inputs; returns their names. Nothing else in `out` is touched."""
    if manifest is None:
        return []
    removed = []
    for name in recorded_files(out, manifest):
        p = out / name
        if _same_as_any(p, inputs):
            continue
        p.unlink()
        removed.append(name)
    return removed


class RunRecord:
    """The manifest of the run now writing into `out`; see the module docstring.

    `previous` is the manifest found there (when resuming: its runs and the recorded files
    `kept` carry over). Write a file as `temp_path(name)`, then `commit([name, ...])`.
    """

    def __init__(
        self,
        out: pathlib.Path,
        ident: dict[str, Any],
        previous: dict[str, Any] | None = None,
        kept: dict[str, str] | None = None,
    ):
        self.out = out
        self.token = secrets.token_hex(8)
        self.had_manifest = previous is not None
        runs = list(previous["runs"]) if previous else []
        self.data: dict[str, Any] = {
            "format": FORMAT,
            "identity": ident,
            "runs": runs + [self.token],
            "written": dict(kept or {}),
            "complete": False,
        }
        self.tmp = out / f"{TEMP_PREFIX}{self.token}"

    def _save(self) -> None:
        from ..inputs._atomic import write_atomically

        write_atomically(self.out / MANIFEST, json.dumps(self.data, indent=2) + "\n")

    def start(self) -> None:
        """Record the run (and its temporary folder) before anything else is written."""
        self._save()
        self.tmp.mkdir()

    def temp_path(self, name: str) -> pathlib.Path:
        return self.tmp / name

    def commit(self, names: Sequence[str]) -> None:
        """Record the files `names` written complete in the temporary folder, then move them
        into `out` (a kill in between leaves a record that no file matches: not kept)."""
        for name in names:
            self.data["written"][name] = sha256_file(self.tmp / name)
        self._save()
        for name in names:
            os.replace(self.tmp / name, self.out / name)

    def finish(self) -> None:
        self.data["complete"] = True
        self._save()
        shutil.rmtree(self.tmp, ignore_errors=True)

    def abandon(self, created_out: bool) -> None:
        """After a failure or an interrupt: remove the temporary folder; and the manifest when
        this run wrote nothing and found none (so that the next run is not refused)."""
        shutil.rmtree(self.tmp, ignore_errors=True)
        if not self.data["written"] and not self.had_manifest:
            (self.out / MANIFEST).unlink(missing_ok=True)
            if created_out:
                try:
                    self.out.rmdir()
                except OSError:
                    pass

    @contextlib.contextmanager
    def abandoned_on_error(self, created_out: bool) -> Iterator[None]:
        """The block that writes the run: any error or interrupt in it `abandon`s the run."""
        try:
            yield
        except BaseException:
            self.abandon(created_out)
            raise
