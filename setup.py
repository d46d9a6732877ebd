# The compiled kernels are optional: without a C compiler the package still installs and
# the same code runs in Python.  common/model/_plant.c is the simulator's physics step (it
# takes the model's formulas from common/model/omni.h), common/model/_wire.c the datagram
# decoder and encoder, common/model/_tracefmt.c the trace's CSV formatting (the bytes of
# np.savetxt), and tests hold each equal to its Python reference; common/hal/_hdservo.c is
# the OpenHaptics servo callback.  -ffp-contract=off: no fused multiply-add where Python
# rounds twice.
#
# The modules every tick runs (common.model.compiled.MODULES) are compiled with mypyc, a
# build requirement (pyproject.toml): the same source, made a C extension, about twice as
# fast in the daemons' loop and the virtual runner alike.  Where mypyc is missing they stay
# Python.  The build records each source's hash in common/model/_compiled.json, so that a
# source edited after the build runs from its source, never as the stale compiled code.
import hashlib
import importlib.util
import json
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

FLAGS = ["-O2", "-ffp-contract=off"]
HEADERS = ["common/model/omni.h"]

HERE = Path(__file__).resolve().parent
MANIFEST = HERE / "common" / "model" / "_compiled.json"
NO_EXTENSIONS = bool(os.environ.get("TELEOP_NO_EXTENSIONS"))
"""Set by ``make`` for pip's editable install: the package and its dependencies only, the
extensions then built in place (``setup.py build_ext --inplace``), where a rebuild reuses them."""
REQUIRED = bool(os.environ.get("TELEOP_REQUIRE_EXTENSIONS"))
"""Set by ``make`` where a C compiler exists: an extension that does not build stops the build
(an optional one would leave its previous library in place, in an in-place build)."""


def group_module():
    """common/model/compiled.py (the group and its libraries' names), read without importing the package."""
    spec = importlib.util.spec_from_file_location("_teleop_compiled", HERE / "common" / "model" / "compiled.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


MYPYC: dict = {"extensions": [], "digests": {}}
"""The mypyc extensions and the hash of each module's source as mypyc read it (for the manifest)."""


def mypyc_extensions() -> list[Extension]:
    try:
        from mypyc.build import mypycify
    except ImportError:
        MANIFEST.unlink(missing_ok=True)  # nothing compiled now: no record that says otherwise
        return []
    group = group_module()
    modules = group.MODULES
    paths = [os.path.join(*m.split(".")) + ".py" for m in modules]
    MYPYC["digests"] = {m: hashlib.sha256((HERE / p).read_bytes()).hexdigest() for m, p in zip(modules, paths)}
    # One shared library for the group (compiled.LIBRARY), written as one C file per module
    # (multi_file) beside a small shim extension per module.  mypyc rewrites a generated C
    # file only where its text changed and BuildExt compiles only the files whose object is
    # older (on every core): a one-line edit of one module recompiles that module's C and
    # links the library again.  One library, not one per module: the calls between the
    # modules stay inside it and its runtime is one copy (22 libraries ran the loop 10 %
    # slower, docs/performance.md, session 13).  No mypy cache (os.devnull): mypyc's
    # incremental mode has lost the layout of a cached module's classes (attributes of
    # float type defined by a bitmap) and failed; without it mypy reads the group afresh,
    # some seconds.
    # --config-file= : not pyproject.toml's [tool.mypy], which is make lint's check of the whole package
    exts = mypycify(["--config-file=", "--ignore-missing-imports", "--follow-imports=silent",
                     f"--cache-dir={os.devnull}"] + paths,
                    opt_level="3", group_name=group.LIBRARY, multi_file=True)
    # mypyc 2.5 writes a dotted group's own headers in the package's folder of the build
    # directory (build/common/) but its modules' C files, which include them, at the top
    # (build/): that folder on the include path, and its headers among the library's
    # dependencies (a changed header recompiles every C file of the library)
    package_dir = os.path.join("build", *group.LIBRARY.split(".")[:-1])
    headers = sorted(str(h) for h in Path(package_dir).glob("__native*.h"))
    for ext in exts:
        if ext.name == group.LIBRARY + "__mypyc":
            ext.include_dirs.append(package_dir)
            ext.depends = sorted(set(ext.depends or []) | set(headers))
    for ext in exts:
        # the generated C compares a float with itself to test for NaN; no fused multiply-add,
        # as in the kernels (bit-for-bit the arithmetic of the interpreted source)
        ext.extra_compile_args = list(ext.extra_compile_args or []) + ["-ffp-contract=off",
                                                                       "-Wno-error=tautological-compare"]
        ext.optional = not REQUIRED  # without a C compiler the package installs and runs the source
    MYPYC["extensions"] = exts
    return exts


class BuildExt(build_ext):
    """build_ext that writes common/model/_compiled.json after the build, naming only the
    modules whose extension and library built (or were already up to date): one that failed
    to compile, optional, is left out, so that it runs from its source rather than as the
    library a previous build left in place."""

    failed: set[str] = set()

    def finalize_options(self):
        # every core, where no --parallel says otherwise: the wheel pip builds (the compose
        # image's build stage) compiles its 26 extensions two at a time here, not one by one
        if self.parallel is None:
            self.parallel = os.cpu_count() or 1
        super().finalize_options()

    def build_extension(self, ext):
        compile_ = self.compiler.compile
        if len(ext.sources) > 1:
            self.compiler.compile = self._stale_objects_only(compile_)
        try:
            super().build_extension(ext)
        except Exception:
            self.failed.add(ext.name)
            raise
        finally:
            self.compiler.compile = compile_

    def _stale_objects_only(self, compile_):
        """The compiler's ``compile`` for an extension of many C files (mypyc's group library,
        one file per module, and its runtime's): only the files whose object is older than the
        file, than a header the extension depends on or than this setup.py (its flags), and
        those on every core; the others' objects are linked as they are.  distutils compiles
        every file of an extension once any changed (a one-line edit of one module compiled
        all 41, about a minute here, against some 10 s for its own)."""
        def compile(sources, output_dir=None, depends=None, **kwargs):
            objects = self.compiler.object_filenames(sources, strip_dir=0, output_dir=output_dir or "")
            inputs = [__file__, *(d for d in depends or () if os.path.exists(d))]
            newest = max(os.path.getmtime(d) for d in inputs)

            def stale(src, obj):
                return not os.path.exists(obj) or os.path.getmtime(obj) < max(newest, os.path.getmtime(src))

            todo = [src for src, obj in zip(sources, objects) if self.force or stale(src, obj)]
            for obj in objects:  # (made before the threads, which would race to make them)
                os.makedirs(os.path.dirname(obj) or ".", exist_ok=True)
            with ThreadPoolExecutor(max(1, self.parallel or 1)) as pool:
                for _ in pool.map(lambda src: compile_([src], output_dir=output_dir, depends=depends, **kwargs), todo):
                    pass
            return objects
        return compile

    def run(self):
        super().run()
        if not MYPYC["extensions"]:
            return
        group = group_module()
        library_failed = group.LIBRARY + "__mypyc" in self.failed  # (then no module of the group is compiled)
        modules = {m: d for m, d in MYPYC["digests"].items() if m not in self.failed and not library_failed}
        text = json.dumps({"compiler": "mypyc", "modules": modules}, indent=1) + "\n"
        MANIFEST.write_text(text)
        if not self.inplace:  # a wheel: the record goes with the built package too
            target = Path(self.build_lib) / "common" / "model" / "_compiled.json"
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(text)


EXTENSIONS = [] if NO_EXTENSIONS else mypyc_extensions() + [
    Extension("common.model._plant", sources=["common/model/_plant.c"], depends=HEADERS,
              include_dirs=["common/model"], optional=not REQUIRED, extra_compile_args=FLAGS),
    Extension("common.model._wire", sources=["common/model/_wire.c"], optional=not REQUIRED, extra_compile_args=FLAGS),
    Extension("common.model._tracefmt", sources=["common/model/_tracefmt.c"], optional=not REQUIRED,
              extra_compile_args=FLAGS),
    # The OpenHaptics servo callback: optional for the package, required by the openhaptics
    # backend, which names it when it is missing.
    Extension("common.hal._hdservo", sources=["common/hal/_hdservo.c"], optional=not REQUIRED,
              extra_compile_args=FLAGS + ["-std=c11"]),
]
setup(cmdclass={"build_ext": BuildExt}, ext_modules=EXTENSIONS)
