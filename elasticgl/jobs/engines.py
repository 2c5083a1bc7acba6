"""Where a job's items run: in this process, in N local processes, or on a Ray cluster.

An engine has two stages, both yielding results as they finish (in any order):

* :meth:`detect`: landmark detection for the inputs that need it (CPU work);
* :meth:`render`: items, in chunks that keep one input's items together so that a
  worker reads each photo and places each expression once.

Every worker holds one :class:`~elasticgl.jobs.work.Worker`, so one renderer and one GL
context, made lazily on the thread of its first call: EGL makes a context current on
one thread only, and Ray runs an actor's calls on another thread than its constructor.
The driver (:func:`elasticgl.jobs.run.run_job`) writes every file and manifest row.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from elasticgl.errors import UserError
from elasticgl.jobs.spec import JobSpec
from elasticgl.jobs.work import ItemResult, Task, Worker

#: (input index, image path, face index or "all") of a detection job.
DetectJob = tuple[int, Path, int | str]
#: (input index, landmarks as a list of pairs or None, the error or None, notes). With
#: face "all" the landmarks are every face's 68 points, one face after the other.
DetectResult = tuple[int, Any, str | None, tuple[str, ...]]


def detect_one(job: DetectJob) -> DetectResult:
    """Detect the landmarks of one input (full resolution, dlib), errors as text."""
    from elasticgl.face.landmarks import ALL_FACES, detect_faces, detect_landmarks
    from elasticgl.io.images import read_image

    index, path, face = job
    notes: list[str] = []
    try:
        image = read_image(path)
        if face == ALL_FACES:
            faces = detect_faces(image)
            if len(faces) > 1:
                notes.append(f"found {len(faces)} faces; --face all renders every one")
            points = [p for one in faces for p in one.tolist()]
        else:
            points = detect_landmarks(image, face=int(face), notes=notes).tolist()
    except UserError as exc:
        message = str(exc)
        error = message if message.startswith(str(path)) else f"{path}: {message}"
        return index, None, error, ()
    return index, points, None, tuple(f"{path}: {n}" for n in notes)


def chunks(tasks: Sequence[Task], size: int) -> list[list[Task]]:
    """Consecutive runs of at most ``size`` tasks, never spanning two inputs."""
    out: list[list[Task]] = []
    for task in tasks:
        if out and len(out[-1]) < size and out[-1][-1].item.input == task.item.input:
            out[-1].append(task)
        else:
            out.append([task])
    return out


def chunk_size(spec: JobSpec, count: int, workers: int) -> int:
    """Items per chunk: one input's intensities x variants, fewer when work is scarce."""
    per_expression = len(spec.intensities) * spec.variants
    return max(1, min(per_expression, math.ceil(count / (4 * workers))))


class DefaultEngine:
    """This process (``workers=1``, with an optional renderer given) or N spawned processes."""

    def __init__(self, spec: JobSpec, *, workers: int = 1, renderer: Any = None) -> None:
        self.spec = spec
        self.workers = workers
        self._renderer = renderer
        self._pool: Any = None
        self._local: Worker | None = None

    def _get_pool(self) -> Any:
        if self._pool is None:
            import multiprocessing

            context = multiprocessing.get_context("spawn")  # a fresh GL state per process
            self._pool = context.Pool(
                self.workers, initializer=_init_process, initargs=(self.spec,)
            )
        return self._pool

    def detect(self, jobs: Sequence[DetectJob]) -> Iterator[DetectResult]:
        if self.workers == 1 or len(jobs) == 1:
            yield from map(detect_one, jobs)
        else:
            yield from self._get_pool().imap_unordered(detect_one, jobs)

    def render(self, tasks: Sequence[Task]) -> Iterator[ItemResult]:
        size = chunk_size(self.spec, len(tasks), self.workers)
        if self.workers == 1:
            if self._local is None:
                self._local = Worker(self.spec, renderer=self._renderer)
            for chunk in chunks(tasks, size):
                for task in chunk:
                    yield self._local.render(task)
            return
        for results in self._get_pool().imap_unordered(_render_chunk, chunks(tasks, size)):
            yield from results

    def close(self) -> None:
        if self._local is not None:
            self._local.close()
            self._local = None
        if self._pool is not None:
            self._pool.terminate()
            self._pool.join()
            self._pool = None


_PROCESS_WORKER: Worker | None = None


def _init_process(spec: JobSpec) -> None:
    import signal

    global _PROCESS_WORKER
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver handles Ctrl-C
    _PROCESS_WORKER = Worker(spec)


def _render_chunk(chunk: list[Task]) -> list[ItemResult]:
    assert _PROCESS_WORKER is not None
    return [_PROCESS_WORKER.render(task) for task in chunk]


# --------------------------------------------------------------------------- Ray


class RenderActor:
    """A Ray actor's body: one :class:`Worker`, its renderer made on the first call."""

    def __init__(self, spec: JobSpec) -> None:
        self.spec = spec
        self.worker: Worker | None = None  # made in render(), on the thread Ray calls it on

    def render(self, chunk: list[Task]) -> list[ItemResult]:
        if self.worker is None:
            self.worker = Worker(self.spec)
        return [self.worker.render(task) for task in chunk]

    def close(self) -> None:
        if self.worker is not None:
            self.worker.close()
            self.worker = None


def import_ray() -> Any:
    """``ray``, or a one-line error naming the extra to install."""
    try:
        import ray
    except ImportError:
        raise UserError(
            "--engine ray needs Ray: pip install 'elasticgl[ray]' (or use --engine default)"
        ) from None
    return ray


class RayEngine:
    """Detection as Ray tasks, rendering in a pool of ``workers`` actors, one renderer each.

    Without ``address`` a one-machine cluster is started (and stopped at :meth:`close`);
    with one, the job joins that cluster. On a cluster with GPUs every actor asks for one.
    Inputs are read by the workers, so on several machines they must be on a shared
    filesystem; outputs and the manifest are written by the driver.
    """

    def __init__(self, spec: JobSpec, *, workers: int = 1, address: str | None = None) -> None:
        self.spec = spec
        self.workers = workers
        self.ray = ray = import_ray()
        self._started = False
        if not ray.is_initialized():
            options: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address is None:
                options["num_cpus"] = max(workers, os.cpu_count() or 1)
                # the workers import elasticgl from where this process does: Ray starts them
                # in this process's working folder, where a source checkout would otherwise
                # shadow the installed package (other bundled files, other results)
                import elasticgl

                package_root = str(Path(elasticgl.__file__).resolve().parents[1])
                paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
                paths = [package_root, *(p for p in paths if p != package_root)]
                options["runtime_env"] = {"env_vars": {"PYTHONPATH": os.pathsep.join(paths)}}
            try:
                ray.init(address=address, **options)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise UserError(f"--engine ray: cannot start or join Ray ({exc})") from None
            self._started = True
        self._actors: list[Any] = []

    def detect(self, jobs: Sequence[DetectJob]) -> Iterator[DetectResult]:
        ray = self.ray
        remote = ray.remote(num_cpus=1)(detect_one)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(done)

    def _make_actors(self) -> list[Any]:
        if not self._actors:
            ray = self.ray
            gpus = 1 if ray.cluster_resources().get("GPU", 0) >= 1 else 0
            actor = ray.remote(num_cpus=1, num_gpus=gpus)(RenderActor)
            self._actors = [actor.remote(self.spec) for _ in range(self.workers)]
        return self._actors

    def render(self, tasks: Sequence[Task]) -> Iterator[ItemResult]:
        ray = self.ray
        queue = chunks(tasks, chunk_size(self.spec, len(tasks), self.workers))
        queue.reverse()
        actors = self._make_actors()
        owner: dict[Any, Any] = {}
        for actor in actors:  # two chunks in flight per actor: one running, one waiting
            for _ in range(2):
                if queue:
                    owner[actor.render.remote(queue.pop())] = actor
        while owner:
            done, _ = ray.wait(list(owner), num_returns=1)
            ref = done[0]
            actor = owner.pop(ref)
            if queue:
                owner[actor.render.remote(queue.pop())] = actor
            yield from ray.get(ref)

    def close(self) -> None:
        ray = self.ray
        for actor in self._actors:
            try:
                ray.get(actor.close.remote(), timeout=30)
            except Exception:
                pass
            ray.kill(actor)
        self._actors = []
        if self._started:
            ray.shutdown()
            self._started = False


def make_engine(spec: JobSpec, *, renderer: Any = None) -> DefaultEngine | RayEngine:
    """The engine the job asks for (``renderer``: reuse one, default engine with 1 worker)."""
    if spec.engine == "ray":
        return RayEngine(spec, workers=spec.workers, address=spec.address)
    return DefaultEngine(spec, workers=spec.workers, renderer=renderer)
