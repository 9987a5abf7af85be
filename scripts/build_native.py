"""Compile the 1 kHz loop's modules with mypyc (``make native``): see backend/native.py.

Writes ``build/native/<python tag>/`` (or ``REACHASSIST_NATIVE_DIR``) atomically: the C extensions,
laid out by module name, and a manifest with the SHA-256 of the sources they were made from.
Does nothing when that build is already current. Needs a C compiler, mypy and setuptools (the
``native`` dependency group).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from backend import native

ROOT = Path(__file__).resolve().parent.parent


def build(out: Path) -> None:
    import mypy.version
    from mypyc.build import mypycify
    from setuptools import setup

    paths = [str(ROOT.joinpath(*m.split(".")).with_suffix(".py")) for m in native.MODULES]
    work = Path(tempfile.mkdtemp(prefix="reachassist-native-"))
    staging = out.with_name(out.name + ".new")
    shutil.rmtree(staging, ignore_errors=True)
    try:
        os.chdir(ROOT)  # mypy reads the project's configuration and finds the modules from here
        digest = native.source_digest()  # before compiling: a file edited meanwhile makes it stale
        ext = mypycify(
            paths,
            opt_level="3",
            group_name=native.GROUP,
            target_dir=str(work / "c"),
        )
        # setuptools would read the project's pyproject.toml in the project root: build elsewhere
        os.chdir(work)
        setup(
            name="reachassist-native",
            packages=[],
            py_modules=[],
            ext_modules=ext,
            script_name="build_native",
            script_args=[
                "--quiet",
                "build_ext",
                "--build-lib",
                str(staging),
                "--build-temp",
                str(work / "tmp"),
            ],
        )
        files = [native.extension_path(staging, m) for m in native.MODULES]
        files.append(native.extension_path(staging, f"{native.GROUP}__mypyc"))
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise SystemExit(f"build_native: mypyc did not produce {missing}")
        manifest = {
            "modules": list(native.MODULES),
            "sources_sha256": digest,
            "mypy": mypy.version.__version__,
            "python": sys.version.split()[0],
            "built": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        (staging / native.MANIFEST).write_text(json.dumps(manifest, indent=2) + "\n")
        shutil.rmtree(out, ignore_errors=True)
        staging.rename(out)
    finally:
        os.chdir(ROOT)
        shutil.rmtree(work, ignore_errors=True)
        shutil.rmtree(staging, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if the build is current")
    ap.add_argument(
        "--optional",
        action="store_true",
        help="a failed build is a warning (the loop then runs as Python), not an error",
    )
    args = ap.parse_args(argv)
    out = native.native_dir()
    files, reason = native.check(out)
    if files is not None and not args.force:
        print(f"compiled loop up to date ({reason})")
        return 0
    print(f"compiling the 1 kHz loop with mypyc into {out} ({reason}) ...", flush=True)
    start = time.perf_counter()
    try:
        build(out)
        files, reason = native.check(out)
        if files is None:
            raise RuntimeError(f"the new build is not usable: {reason}")
    except (Exception, SystemExit) as exc:  # a compiler missing, a mypyc error, ...
        print(f"build_native: {exc}", file=sys.stderr)
        if args.optional:
            print(
                "build_native: WARNING the 1 kHz loop will run as Python (slower)", file=sys.stderr
            )
            return 0
        return 1
    print(f"compiled {len(native.MODULES)} modules in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
