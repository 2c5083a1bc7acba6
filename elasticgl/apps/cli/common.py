"""What the subcommands share: argument types, warnings, the renderer, the expression options.

Every subcommand module exposes ``add_parser(subparsers)`` and ``run(args) -> int``; this
module holds what more than one of them needs.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias

from elasticgl.errors import UserError

if TYPE_CHECKING:
    import numpy as np

    from elasticgl.core.controls import ControlVector
    from elasticgl.core.mouth import MouthLayer
    from elasticgl.expression import Expression
    from elasticgl.face.creases import CreaseSpec
    from elasticgl.face.detail import DetailSpec
    from elasticgl.gpu.renderer import Renderer

#: The bundled sample portrait and its example scene.
SAMPLE_IMAGE = "hopper.jpg"
SAMPLE_SCENE = "hopper_smile.toml"

#: What ``ArgumentParser.add_subparsers`` returns (argparse does not name the class publicly).
Subparsers: TypeAlias = "argparse._SubParsersAction[argparse.ArgumentParser]"


def number(*, minimum: float, inclusive: bool) -> Callable[[str], float]:
    """An argparse type: a finite number > ``minimum`` (or >= when ``inclusive``)."""
    relation = ">=" if inclusive else ">"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        ok = value >= minimum if inclusive else value > minimum
        if not (math.isfinite(value) and ok):
            raise argparse.ArgumentTypeError(
                f"must be a finite number {relation} {minimum:g}, got {text!r}"
            )
        return value

    return parse


positive_float = number(minimum=0.0, inclusive=False)
nonnegative_float = number(minimum=0.0, inclusive=True)


def steps(text: str) -> int:
    """An argparse type: a Newton step count, 0 to ``MAX_NEWTON_STEPS`` (64)."""
    from elasticgl.core.controls import MAX_NEWTON_STEPS

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if not 0 <= value <= MAX_NEWTON_STEPS:
        raise argparse.ArgumentTypeError(f"must be between 0 and {MAX_NEWTON_STEPS}, got {value}")
    return value


def face_index(text: str) -> int:
    """An argparse type: which detected face, 0 (the largest) or more."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0 (0 is the largest face), got {value}")
    return value


def face_choice(text: str) -> int | str:
    """An argparse type: a face index (:func:`face_index`) or ``all`` (every detected face)."""
    from elasticgl.face.landmarks import ALL_FACES

    if text.strip().lower() == ALL_FACES:
        return ALL_FACES
    try:
        return face_index(text)
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (or 'all')") from None


def add_quiet(p: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress bar, summary or ``wrote ...`` line."""
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="print no progress bar, summary or 'wrote OUT (...)' line (warnings and errors "
        "still print)",
    )


def human_size(count: int) -> str:
    """A byte count for people: ``812 B``, ``14.2 kB``, ``3.1 MB``, ``1.20 GB`` (powers of 1000)."""
    if count < 1000:
        return f"{count} B"
    for unit, factor in (("kB", 1e3), ("MB", 1e6)):
        if count < factor * 999.95:
            return f"{count / factor:.1f} {unit}"
    return f"{count / 1e9:.2f} GB"


def path_size(path: Path) -> int:
    """Bytes of a file, or of every file under a folder."""
    if path.is_dir():
        return sum(f.stat().st_size for f in path.rglob("*") if f.is_file())
    return path.stat().st_size


def wrote(
    args: argparse.Namespace,
    path: Path | str,
    *,
    shape: tuple[int, ...] | None = None,
    frames: int | None = None,
    what: str | None = None,
) -> None:
    """Print ``wrote OUT (W x H, N frames, size)`` on stderr unless ``--quiet``.

    ``shape`` is an image's (H, W, ...); ``what`` replaces the size part (``68 points``).
    """
    if getattr(args, "quiet", False):
        return
    path = Path(path)
    parts = []
    if shape is not None:
        parts.append(f"{shape[1]} x {shape[0]}")
    if frames is not None:
        parts.append(f"{frames} frame" + ("" if frames == 1 else "s"))
    if what is not None:
        parts.append(what)
    parts.append(human_size(path_size(path)))
    print(f"wrote {path} ({', '.join(parts)})", file=sys.stderr)


def field_step(text: str) -> float | str:
    """An argparse type: ``auto``, ``exact`` or a grid spacing in pixels (>= 0.5)."""
    from elasticgl.core.controls import FIELD_STEP_MAX, FIELD_STEP_MIN

    if text in ("auto", "exact"):
        return text
    value = positive_float(text)
    if value < FIELD_STEP_MIN:
        raise argparse.ArgumentTypeError(
            f"must be >= {FIELD_STEP_MIN:g} px (finer is what 'exact' gives), got {text!r}"
        )
    if value > FIELD_STEP_MAX:
        raise argparse.ArgumentTypeError(f"must be <= {FIELD_STEP_MAX:g} px, got {text!r}")
    return value


#: The help of ``--detail-mode`` (render, animate, batch, preview).
DETAIL_MODE_HELP = (
    "how the preset's or scene's detail is carried: 'bands' replaces fine Laplacian bands "
    "with an expressive photo's (the default), 'ratio' multiplies the face by the shading "
    "ratio of an expressive photo to the same person's neutral one (Liu et al. 2001; only "
    "presets with a ratio pair have one: happy); default: what the [detail] table says"
)


def add_detail_mode_option(p: argparse.ArgumentParser) -> None:
    """Add ``--detail-mode bands|ratio`` (default None: the ``[detail]`` table's own)."""
    from elasticgl.core.detail import DETAIL_TRANSFERS

    p.add_argument("--detail-mode", choices=DETAIL_TRANSFERS, default=None, help=DETAIL_MODE_HELP)


def detail_strength(text: str) -> float:
    """An argparse type: a detail strength in [0, MAX_DETAIL_STRENGTH]."""
    from elasticgl.face.detail import MAX_DETAIL_STRENGTH

    value = nonnegative_float(text)
    if value > MAX_DETAIL_STRENGTH:
        raise argparse.ArgumentTypeError(
            f"must be in [0, {MAX_DETAIL_STRENGTH:g}] (1 = the source's own detail), got {text!r}"
        )
    return value


#: The most ``--creases`` may be (4 times the default depth).
MAX_CREASES = 4.0
#: ``--creases``'s help, shared by render, animate, batch and preview.
CREASES_HELP = (
    "crease strength: folds and bulges from the expression's own strain on the face's "
    "skin (docs/method.md E7); 0 = off (renders as without the layer), 1 = default, "
    f"at most {MAX_CREASES:g}; a preset's 'creases' multiplies it"
)


def crease_strength(text: str) -> float:
    """An argparse type: a crease strength in [0, MAX_CREASES]."""
    value = nonnegative_float(text)
    if value > MAX_CREASES:
        raise argparse.ArgumentTypeError(
            f"must be in [0, {MAX_CREASES:g}] (0 = off, 1 = default), got {text!r}"
        )
    return value


def open_renderer() -> Renderer:
    """Make the headless renderer, turning a missing EGL/OpenGL into a one-line error."""
    from elasticgl.gpu.renderer import Renderer

    try:
        return Renderer()
    except RuntimeError as exc:
        raise UserError(str(exc)) from None


def warn(message: str) -> None:
    """Print ``elasticgl: warning: MESSAGE`` on stderr."""
    print(f"elasticgl: warning: {message}", file=sys.stderr)


# --------------------------------------------------------------------------- expression options


def add_expression_options(p: argparse.ArgumentParser) -> None:
    """The options that say which expression to render, for ``render`` (``batch`` has
    its own: defaults of None, so that a job file's keys fill in what is not given)."""
    from elasticgl.core.controls import DEFAULT_NEWTON_STEPS, NEWTON_TOLERANCE

    p.add_argument(
        "--controls",
        type=Path,
        metavar="SCENE.toml",
        help="scene file with [[control]] vectors in pixels",
    )
    p.add_argument(
        "--preset",
        metavar="NAME|FILE",
        help="an expression preset: a bundled name (see 'elasticgl presets') or a .toml "
        "file, placed on the face's 68 landmarks (not with --controls)",
    )
    add_au_option(p)
    p.add_argument(
        "--intensity",
        type=nonnegative_float,
        default=1.0,
        metavar="S",
        help="expression intensity: scales every d0 and the detail strength (default 1; "
        "0 gives the input unchanged)",
    )
    p.add_argument(
        "--landmarks",
        type=Path,
        metavar="FILE",
        help="with --preset: the face's 68 landmarks (JSON or CK+ text); default: bundled "
        "for the sample faces, else detected (needs the elasticgl[landmarks] extra)",
    )
    p.add_argument(
        "--face",
        type=face_choice,
        default=0,
        metavar="N|all",
        help="with --preset: which detected face, largest first (default 0, the largest), "
        "or 'all': every face, each with its own landmarks and vectors, in one render",
    )
    p.add_argument(
        "--detail",
        type=Path,
        metavar="PHOTO",
        help="with --preset: an expressive photo to take the preset's detail regions from "
        "(its landmarks bundled or detected) instead of the preset's own",
    )
    p.add_argument(
        "--detail-landmarks",
        type=Path,
        metavar="FILE",
        help="with --detail: the detail photo's own 68 landmarks (JSON or CK+ text) instead "
        "of bundled or detected ones",
    )
    add_mouth_options(p)
    p.add_argument(
        "--iterations",
        type=steps,
        default=None,
        help="at most this many Newton steps of the exact inverse warp; each pixel stops at "
        f"a {NEWTON_TOLERANCE:g} px residual (default {DEFAULT_NEWTON_STEPS})",
    )
    p.add_argument(
        "--field-step",
        type=field_step,
        default="auto",
        metavar="PX|auto|exact",
        help="spacing of the coarse force-field grid in pixels; 'exact' evaluates "
        "the force sum per pixel (default auto: bilinear error < 0.08 px)",
    )
    p.add_argument(
        "--no-detail",
        action="store_true",
        help="skip the scene's or preset's detail (the Laplacian-pyramid pass)",
    )
    p.add_argument(
        "--detail-strength",
        type=detail_strength,
        default=None,
        metavar="S",
        help="override the detail strength of the scene or preset (0 = none, 1 = full)",
    )
    add_detail_mode_option(p)
    p.add_argument("--creases", type=crease_strength, default=1.0, metavar="S", help=CREASES_HELP)
    p.add_argument(
        "--check",
        action="store_true",
        help="with --preset: run 'elasticgl check' on the input and its render (landmarks "
        "detected on both) and report it; a failed check makes the exit status 1",
    )
    add_protect_options(p)


def add_protect_options(
    p: argparse.ArgumentParser, *, defaults: Any = False, size: str = "the photo's size"
) -> None:
    """``--protect MASK.png``, ``--no-fade`` and ``--allow-folds`` (docs/method.md 4.12,
    4.4). ``defaults``: the flags' default (None for batch, whose job file may set them);
    ``size``: the mask's size (``video``: the clip's frame size)."""
    still = (
        "it must stay still (glasses frames, a hat, the background)"
        if size == "the photo's size"
        else "every frame must stay still (a logo, a caption, the background: the mask stays "
        "where it is in the frame)"
    )
    p.add_argument(
        "--protect",
        type=Path,
        default=None,
        metavar="MASK.png",
        help=f"a picture of {size}, white where {still}; the warp fades to nothing there",
    )
    p.add_argument(
        "--no-fade",
        action="store_const",
        const=True,
        default=defaults,
        help="with --preset: let the warp reach past the face's outline and hairline (by "
        "default it fades to nothing outside them, so hats and hair do not bend)",
    )
    p.add_argument(
        "--allow-folds",
        action="store_const",
        const=True,
        default=defaults,
        help="render even where the warp folds over itself (a smeared image; by default a "
        "folding expression is refused with exit status 2)",
    )


def protect_picture(
    path: Path | None, shape: tuple[int, ...], *, of: str = "the photo"
) -> np.ndarray | None:
    """The ``--protect`` picture, read and checked against the size of ``of`` (the photo,
    or a video's frames; one line naming the file), or None."""
    if path is None:
        return None
    from elasticgl.io.images import read_image

    picture = read_image(path)
    if picture.shape[:2] != tuple(shape[:2]):
        raise UserError(
            f"{path}: the protect mask is {picture.shape[1]}x{picture.shape[0]}, {of} "
            f"{shape[1]}x{shape[0]}: they must be the same size"
        )
    return picture


def fold_refusal(origin: str, report: Any, controls: Sequence[ControlVector]) -> UserError:
    """The one-line refusal of a folding expression (``--allow-folds`` renders it)."""
    return UserError(
        f"{origin}: {report.describe(controls)}; the render would smear there: weaken it "
        "(--intensity), or give --allow-folds to render it anyway"
    )


def add_au_option(p: argparse.ArgumentParser) -> None:
    """``--au AU[:INTENSITY]``, repeatable: FACS action units alone or on the preset."""
    p.add_argument(
        "--au",
        action="append",
        metavar="AU[:INTENSITY]",
        help="a FACS action unit, repeatable, alone or on top of --preset (docs/aus.md): "
        "12, R12A, 6:C, L14:0.3 (intensity a number in [0, 1] or a letter A-E; "
        "'elasticgl aus' lists them); a unit the preset has is replaced on its side",
    )


def has_landmark_expression(args: argparse.Namespace) -> bool:
    """Whether the expression is placed on landmarks: a --preset or --au."""
    return args.preset is not None or bool(getattr(args, "au", None))


def expression_preset(args: argparse.Namespace) -> Any:
    """The preset that --preset and --au give together (a name, file or Preset), for the
    check's requirements; None without either."""
    if not getattr(args, "au", None):
        return args.preset
    from elasticgl.face.presets import load_preset
    from elasticgl.face.unit_expressions import with_units

    base = None if args.preset is None else load_preset(args.preset)
    return with_units(base, args.au)


def add_mouth_options(
    p: argparse.ArgumentParser, *, default: str | None = "auto", landmarks: bool = True
) -> None:
    """``--mouth`` and ``--mouth-landmarks`` (docs/mouth.md); ``batch`` defaults to None
    so a job file's ``mouth`` key fills in, and has no ``--mouth-landmarks``."""
    p.add_argument(
        "--mouth",
        default=default,
        metavar="auto|closed|PHOTO|donor:NAME|procedural",
        help="with --preset (or a scene with a [mouth] table): a preset that opens the mouth "
        "parts the lips of every face; its interior from the face's own open mouth, a PHOTO "
        "of the same person with the lips apart (face 0's), a bundled donor (donor:astronaut, "
        "donor:smile, donor:open) or a drawn one (procedural); auto (default) picks; closed "
        "renders every preset's closed variant",
    )
    if not landmarks:
        return
    p.add_argument(
        "--mouth-landmarks",
        type=Path,
        metavar="FILE",
        help="with --mouth PHOTO: the photo's 68 landmarks instead of bundled or detected ones",
    )


def check_expression_options(args: argparse.Namespace) -> None:
    """Reject combinations of the expression options that make no sense together."""
    if args.preset is not None and args.controls is not None:
        raise UserError("give --controls SCENE or --preset NAME|FILE, not both")
    if getattr(args, "au", None) and args.controls is not None:
        raise UserError("--au places action units on the landmarks: not with --controls")
    if not has_landmark_expression(args):
        if getattr(args, "check", False):
            raise UserError("--check needs --preset (its [check] table says what must move)")
        if args.detail is not None:
            raise UserError("--detail needs --preset")
        from elasticgl.io.scene import has_mouth

        opens = has_mouth(args.controls)
        if getattr(args, "crop", None) is None and not opens:  # a scene's mouth: its faces
            if args.landmarks is not None:
                raise UserError("--landmarks needs --preset (or --crop face)")
            if args.face != 0:
                raise UserError("--face needs --preset (or --crop face)")
    if getattr(args, "detail_landmarks", None) is not None and args.detail is None:
        raise UserError("--detail-landmarks gives the --detail photo's points: it needs --detail")
    mouth = getattr(args, "mouth", None)
    if mouth is not None:
        from elasticgl.face.mouth_spec import check_mouth_mode

        check_mouth_mode(mouth, where="--mouth")
    named = mouth is None or mouth in ("auto", "closed", "procedural") or mouth.startswith("donor:")
    if getattr(args, "mouth_landmarks", None) is not None and named:
        raise UserError(
            "--mouth-landmarks gives the --mouth PHOTO's points: it needs --mouth PHOTO"
        )


def nothing_to_apply(image: Path) -> UserError:
    """The error for ``render IMAGE`` with neither ``--preset`` nor ``--controls``."""
    from elasticgl.face.presets import bundled_preset_names

    return UserError(
        f"{image}: nothing to apply: give --preset NAME (bundled: "
        f"{', '.join(bundled_preset_names())}; or a preset .toml) or --controls SCENE.toml"
    )


def note(message: str) -> None:
    """Print ``elasticgl: MESSAGE`` on stderr (information, not a warning)."""
    print(f"elasticgl: {message}", file=sys.stderr)


def face_landmarks(args: argparse.Namespace, image_path: Path, image: np.ndarray) -> list[Any]:
    """The faces ``--face N|all`` and ``--landmarks`` pick: a list of (68, 2) landmarks.

    With several faces detected and one used, says which and how to pick another.
    """
    from elasticgl.face.landmarks import ALL_FACES, faces_for_image, landmarks_for_image

    if args.face != 0 and args.landmarks is not None:
        raise UserError(f"--face {args.face} picks a detected face; not with --landmarks")
    if args.face == ALL_FACES:
        try:
            faces = faces_for_image(image_path, image, landmarks=args.landmarks)
        except UserError as exc:
            raise photo_named(exc, image_path) from None
        if len(faces) > 1:
            note(f"{image_path}: found {len(faces)} faces; rendering all {len(faces)} (--face all)")
        return faces
    notes: list[str] = []
    try:
        points = landmarks_for_image(
            image_path, image, landmarks=args.landmarks, face=args.face, notes=notes
        )
    except UserError as exc:
        raise photo_named(exc, image_path) from None
    for text in notes:
        note(f"{image_path}: {text}")
    return [points]


def photo_named(exc: UserError, image_path: Path) -> UserError:
    """``exc`` naming the photo, where the detector's message does not (no face found,
    ``--face N`` out of range)."""
    message = str(exc)
    if message.startswith(("no face found", "--face")):
        return UserError(f"{image_path}: {message}")
    return exc


def expression_for(
    args: argparse.Namespace,
    image_path: Path,
    image: np.ndarray,
    *,
    faces: Sequence[Any] | None = None,
    scene_controls: Sequence[ControlVector] | None = None,
    protect: np.ndarray | None = None,
) -> Expression:
    """The :class:`~elasticgl.expression.Expression` that --controls or --preset give for
    this image, built by :func:`elasticgl.expression.build_expression` (no GL: call it
    before opening the renderer); its messages (placement notes, a scene made for another
    photo) are printed here.

    ``faces``: the landmarks to place a preset on (default: :func:`face_landmarks`);
    ``scene_controls``: the scene's vectors already moved into ``image`` (a framed input);
    ``protect``: the protect mask's picture, of ``image``'s size (default: ``--protect``,
    read here, or the scene's own ``protect``).
    """
    if protect is None:
        protect = protect_picture(getattr(args, "protect", None), image.shape)
    from elasticgl.expression import ExpressionRequest, build_expression

    if has_landmark_expression(args):
        if faces is None:
            faces = face_landmarks(args, image_path, image)
        request = ExpressionRequest(
            presets=() if args.preset is None else ((args.preset, 1.0),),
            action_units=tuple(getattr(args, "au", None) or ()),
            faces=tuple(faces),
            intensity=args.intensity,
            detail_photo=args.detail,
            detail_landmarks=args.detail_landmarks,
            detail_strength=args.detail_strength,
            use_detail=not args.no_detail,
            detail_mode=getattr(args, "detail_mode", None),
            image_path=image_path,
            landmark_source=str(args.landmarks) if args.landmarks is not None else None,
            mouth=getattr(args, "mouth", None) or "auto",
            mouth_landmarks=getattr(args, "mouth_landmarks", None),
            protect=protect,
            protect_face=not getattr(args, "no_fade", False),
            creases=getattr(args, "creases", 0.0),
        )
    else:
        if args.controls is None:
            raise nothing_to_apply(image_path)
        from elasticgl.io.scene import load_scene

        scene = load_scene(args.controls)
        mouth = getattr(args, "mouth", None) or "auto"
        if scene.mouth_table is not None and mouth != "closed" and faces is None:
            faces = face_landmarks(args, image_path, image)  # a scene's mouth opens on them
        request = ExpressionRequest(
            scene=scene,
            scene_controls=None if scene_controls is None else tuple(scene_controls),
            faces=tuple(faces) if scene.mouth_table is not None and faces is not None else (),
            intensity=args.intensity,
            detail_strength=args.detail_strength,
            use_detail=not args.no_detail,
            detail_mode=getattr(args, "detail_mode", None),
            image_path=image_path,
            label=str(args.controls),
            protect=protect,
            mouth=mouth,
            mouth_landmarks=getattr(args, "mouth_landmarks", None),
        )
    expression = build_expression(request, shape=image.shape)
    for level, text in expression.messages:
        (warn if level == "warning" else note)(text)
    return expression


def check_expression(
    image_path: Path, expression: Expression, capacity: int, *, allow_folds: bool = False
) -> None:
    """The renderer's limits, then the fold checks: the capacity (cheap) first, then the
    expression's own, once-computed fold reports (the warp's, then the mouth's sheets'): a
    folding warp is refused (one line naming the vectors) unless ``allow_folds``, which
    warns instead."""
    sides = sum(len(layer.upper) + len(layer.lower) for layer in expression.mouths)
    check_capacity(image_path, expression.controls, capacity, sides=sides)
    report = expression.fold_report
    if report.folds:
        if not allow_folds:
            raise fold_refusal(expression.origin, report, expression.controls)
        warn(f"{expression.origin}: {report.describe(expression.controls)}")
    mouth = expression.mouth_folds
    if mouth is not None and mouth.folds:
        if not allow_folds:
            raise UserError(
                f"{expression.origin}: {mouth.describe()}; the render would smear there: "
                "weaken it (--intensity), or give --allow-folds to render it anyway"
            )
        warn(f"{expression.origin}: {mouth.describe()}")


def check_capacity(
    image_path: Path, controls: Sequence[ControlVector], capacity: int, *, sides: int = 0
) -> None:
    """A one-line error when ``controls`` (and a mouth layer's ``sides`` vectors) do not
    fit the renderer's uniform block."""
    count = len(controls) + sides
    if count > capacity:
        raise UserError(
            f"{image_path}: {count} control vectors do not fit this GPU's uniform "
            f"block ({capacity} at most, from GL_MAX_UNIFORM_BLOCK_SIZE)"
        )


def detail_inputs(detail: DetailSpec | None) -> tuple[Path, ...]:
    """The files a detail spec reads (its source photo), to protect them from -o."""
    source = getattr(detail, "source", None)
    return (source,) if isinstance(source, Path) else ()


def render_still(
    renderer: Renderer,
    args: argparse.Namespace,
    image_path: Path,
    image: np.ndarray,
    controls: Sequence[ControlVector],
    detail: DetailSpec | None,
    mouth: MouthLayer | Sequence[MouthLayer] | None = None,
    mobility: np.ndarray | None = None,
    creases: CreaseSpec | None = None,
) -> np.ndarray:
    """Warp (and detail, open the mouth, and crease) one image with the renderer; errors
    name the image."""
    import warnings

    from elasticgl.errors import FoldWarning

    from elasticgl.core.mouths import as_layers

    sides = sum(len(layer.upper) + len(layer.lower) for layer in as_layers(mouth))
    check_capacity(image_path, controls, renderer.capacity, sides=sides)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FoldWarning)  # expression_for has said it, by name
        try:
            return renderer.render(
                image,
                controls,
                detail=detail,
                iterations=args.iterations,
                field_step=args.field_step,
                mouth=mouth,
                mobility=mobility,
                creases=creases,
            )
        except UserError as exc:
            raise UserError(f"{image_path}: {exc}") from None
