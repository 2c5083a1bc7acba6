"""The OpenGL context and the shader loader: the only place contexts and programs are made.

Shaders are GLSL files in ``shaders/`` (see :func:`elasticgl.resources.shader_dir`). The
loader resolves ``#include "file"`` lines, injects the defines Python passes right after
the ``#version`` line (so one Python constant is the truth), and rejects a define that the
shader never mentions. GLSL ``#line`` directives keep compiler messages pointing at the
right file and line.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import moderngl

from elasticgl.resources import shader_dir

K = TypeVar("K")

_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$')
_MESSAGE_LOCATION = re.compile(r"\b(\d+):(\d+)\((\d+)\)")  # Mesa: "0:12(3): error"
_NVIDIA_LOCATION = re.compile(r"\b(\d+)\((\d+)\) :")  # NVIDIA: "0(12) : error"

#: The OpenGL version every program needs.
GL_VERSION = 330

EGL_HELP = (
    "OpenGL through EGL could not start ({error}). elasticgl renders headless through EGL; "
    "on Debian/Ubuntu install Mesa's EGL and software renderer with "
    "'sudo apt-get install libegl1 libgl1-mesa-dri' (or your GPU vendor's driver)"
)


def create_context(*, backend: str | None = "egl", share: bool = False) -> moderngl.Context:
    """Create a standalone (headless) OpenGL 3.3+ context.

    Parameters
    ----------
    backend
        ``"egl"`` (default, no display needed) or ``None`` for the platform default (GLX).

    Raises
    ------
    RuntimeError
        EGL or OpenGL is missing; the message says which packages to install.
    """
    kwargs: dict[str, Any] = {"backend": backend} if backend else {}
    try:
        return moderngl.create_standalone_context(require=GL_VERSION, share=share, **kwargs)
    except Exception as exc:
        raise RuntimeError(EGL_HELP.format(error=str(exc).strip() or type(exc).__name__)) from exc


def renderer_string(ctx: moderngl.Context) -> str:
    """``"<GL_RENDERER> / <GL_VERSION>"`` of a context, e.g. ``llvmpipe (LLVM 15) / 4.5 ...``."""
    info = ctx.info
    return f"{info['GL_RENDERER']} / {info['GL_VERSION']}"


def uniform_block_capacity(ctx: moderngl.Context, bytes_per_item: int) -> int:
    """How many items of ``bytes_per_item`` fit one uniform block on this context."""
    return int(ctx.info["GL_MAX_UNIFORM_BLOCK_SIZE"]) // bytes_per_item


def max_texture_size(ctx: moderngl.Context) -> int:
    """``GL_MAX_TEXTURE_SIZE`` of this context in pixels."""
    return int(ctx.info["GL_MAX_TEXTURE_SIZE"])


class ShaderError(RuntimeError):
    """A shader failed to preprocess, compile or link; the message names file and line."""


@dataclass(frozen=True)
class ShaderSource:
    """Preprocessed GLSL and the files its ``#line`` source numbers refer to."""

    text: str
    files: tuple[str, ...]

    def explain(self, message: str) -> str:
        """Rewrite ``N:L(C)`` locations in a compiler message as ``file:L:C``."""

        def repl(match: re.Match[str]) -> str:
            index, line, col = (int(g) for g in match.groups())
            name = self.files[index] if index < len(self.files) else f"source {index}"
            return f"{name}:{line}:{col}"

        def repl_nvidia(match: re.Match[str]) -> str:
            index, line = (int(g) for g in match.groups())
            name = self.files[index] if index < len(self.files) else f"source {index}"
            return f"{name}:{line}:"

        return _NVIDIA_LOCATION.sub(repl_nvidia, _MESSAGE_LOCATION.sub(repl, message))


def preprocess(
    name: str,
    defines: Mapping[str, int | float | str] | None = None,
    *,
    directory: Path | None = None,
) -> ShaderSource:
    """Load ``name`` from the shader folder, resolve includes and inject ``defines``.

    Raises
    ------
    ShaderError
        Missing file, include cycle, no ``#version`` on line 1, or a define that appears
        nowhere in the shader (a misspelt define would otherwise be silently ignored).
    """
    folder = directory if directory is not None else shader_dir()
    files: list[str] = []

    def load(file_name: str, stack: tuple[str, ...]) -> list[str]:
        if file_name in stack:
            raise ShaderError(f"{file_name}: include cycle {' -> '.join((*stack, file_name))}")
        path = folder / file_name
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            raise ShaderError(f"{path}: cannot read shader ({exc.strerror})") from None
        index = len(files)
        files.append(file_name)
        out: list[str] = []
        for number, line in enumerate(lines, start=1):
            match = _INCLUDE.match(line)
            if match:
                child_index = len(files)
                child = load(match.group(1), (*stack, file_name))
                out.append(f"#line 1 {child_index}")
                out.extend(child)
                out.append(f"#line {number + 1} {index}")
            else:
                out.append(line)
        return out

    body = load(name, ())
    if not body or not body[0].startswith("#version"):
        raise ShaderError(f"{name}: line 1 must be the #version directive")
    defines = dict(defines or {})
    text_after_version = "\n".join(body[1:])
    for key in defines:
        if not re.search(rf"\b{re.escape(key)}\b", text_after_version):
            raise ShaderError(f"{name}: unknown define {key!r} (the shader never uses it)")
    header = [body[0], *(f"#define {k} {_glsl_value(v)}" for k, v in defines.items()), "#line 2 0"]
    return ShaderSource("\n".join(header + body[1:]) + "\n", tuple(files))


def _glsl_value(value: int | float | str | bool) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, float):
        return repr(value) if "." in repr(value) or "e" in repr(value) else f"{value}.0"
    return str(value)


def load_program(
    ctx: moderngl.Context,
    vertex: str,
    fragment: str,
    defines: Mapping[str, int | float | str] | None = None,
    *,
    directory: Path | None = None,
) -> moderngl.Program:
    """Compile and link a program from two shader files with ``defines``.

    Each define goes to the stage(s) that mention it; one that neither stage mentions is
    an error. The caller owns the program and must ``release()`` it.

    Raises
    ------
    ShaderError
        Preprocessing, compiling or linking failed; locations are given as ``file:line``.
    """
    defines = dict(defines or {})
    plain = {stage: preprocess(stage, directory=directory).text for stage in (vertex, fragment)}

    def mentioned(stage: str) -> dict[str, int | float | str]:
        return {k: v for k, v in defines.items() if re.search(rf"\b{re.escape(k)}\b", plain[stage])}

    for key in defines:
        if not any(key in mentioned(stage) for stage in (vertex, fragment)):
            raise ShaderError(f"{vertex} + {fragment}: unknown define {key!r}")
    vs = preprocess(vertex, mentioned(vertex), directory=directory)
    fs = preprocess(fragment, mentioned(fragment), directory=directory)
    try:
        return ctx.program(vertex_shader=vs.text, fragment_shader=fs.text)
    except moderngl.Error as exc:
        message = str(exc)
        in_vertex = "vertex" in message.lower() and "fragment" not in message.lower()
        source, stage = (vs, vertex) if in_vertex else (fs, fragment)
        explained = source.explain(message)
        lines = [ln.strip() for ln in explained.splitlines() if ln.strip()]
        first = next((ln for ln in lines if "error" in ln.lower()), lines[-1] if lines else "")
        raise ShaderError(f"{stage}: {first or 'compile or link failed'}") from None


def compile_all(
    ctx: moderngl.Context,
    keys: Iterable[K],
    compile_one: Callable[[K], tuple[moderngl.Program, moderngl.VertexArray]],
) -> dict[K, tuple[moderngl.Program, moderngl.VertexArray]]:
    """Compile a (program, vertex array) per key, all or none: for live shader reloads.

    If one fails, the ones already made are released and the error is raised, so the
    caller keeps the programs it has (the last good ones go on rendering).
    """
    fresh: dict[K, tuple[moderngl.Program, moderngl.VertexArray]] = {}
    try:
        for key in keys:
            fresh[key] = compile_one(key)
    except BaseException:
        release(ctx, *(obj for pair in fresh.values() for obj in reversed(pair)))
        raise
    return fresh


def set_uniform(program: moderngl.Program, name: str, value: object) -> None:
    """Set a uniform if the compiler kept it (unused uniforms are optimised away)."""
    member = program.get(name, None)
    if member is not None:
        member.value = value  # type: ignore[union-attr]


def release(ctx: moderngl.Context, *objects: object | None) -> None:
    """Release GL objects (None is skipped), unbinding a framebuffer that is bound.

    moderngl rebinds "the current framebuffer" when it creates a new one; if that is a
    released framebuffer the rebind fails with GL_INVALID_OPERATION. So a bound
    framebuffer is swapped for the default one (the window's screen, or framebuffer 0 of
    a standalone context) before it is released.
    """
    for obj in objects:
        if obj is None:
            continue
        if isinstance(obj, moderngl.Framebuffer) and ctx.fbo is obj:
            default = ctx.screen if ctx.screen is not None else ctx.detect_framebuffer(0)
            default.use()
        obj.release()  # type: ignore[attr-defined]
