"""The evaluation on a Ray cluster: every (home, stage) a Ray task (docs/scale.md).

:class:`RayRunner` is a :data:`simview.eval.run.HomeRunner`. For every home it submits one Ray
task per stage of :mod:`simview.eval.stages` (explore → queries → split → register → fine-tune
→ register-simview → ARI fine-tunes → episodes → navigate), each declaring the CPUs (and, on a
cluster with GPUs, the GPU) it needs and waiting for the tasks whose outputs it reads. A last
task per home runs :meth:`simview.eval.run.HomeJob.home`, the same code as the sequential run:
it finds every stage fresh in the stage cache, scores the home, runs the verification rows and
draws the figures. So the numbers are those of the sequential run by construction, as long as
each task computes with the same number of threads (``cpus_per_task`` is also the torch thread
count of a task) on the same kind of device.

Every task reads and writes the stage cache ``REPORT_DIR/work`` by path: on a cluster that
directory must be one shared file system mounted at the same path on every node, and every
node needs the same SimView install (and weights under ``SIMVIEW_WEIGHTS``).

Ray is optional (``pip install 'simview[scale]'``); it is imported here only, on use.
"""

from __future__ import annotations

import logging
import os
import socket
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from simview.errors import SimViewError
from simview.eval import stages
from simview.eval.cache import StageCache, Timings, safe_name
from simview.eval.homes import HomeSource
from simview.eval.plan import checkpoint_spec, weights_file
from simview.eval.pool import read_pool
from simview.eval.run import HomeJob
from simview.eval.scoring import HomeScores

log = logging.getLogger(__name__)

__all__ = ["RayRunner", "check_address", "ray_module"]

#: Object store of a Ray instance started here (bytes): paths and scores travel, not crops.
LOCAL_OBJECT_STORE = 256 * 1024 * 1024
#: Seconds to wait for a cluster address to accept a connection.
CONNECT_TIMEOUT_S = 5.0


def ray_module() -> ModuleType:
    """:mod:`ray`, or one line naming what to install."""
    try:
        import ray  # heavy optional dependency, imported on use
    except ImportError:
        raise SimViewError(
            "--ray needs Ray: pip install 'simview[scale]' (or ray==2.60.0)"
        ) from None
    return ray


def check_address(address: str) -> None:
    """Refuse a Ray address that is malformed or does not accept a TCP connection.

    ``auto`` (a cluster started on this machine with ``ray start --head``) is left to Ray.

    Raises:
        SimViewError: no ``HOST:PORT``, or nothing listening there.
    """
    if address == "auto":
        return
    hostport = address.split("://", 1)[-1]
    host, sep, port_s = hostport.rpartition(":")
    if not sep or not host or not port_s.isdigit() or not 0 < int(port_s) < 65536:
        raise SimViewError(
            f"--ray {address!r}: expected HOST:PORT of a Ray head node (e.g. 10.0.0.5:6379), "
            "'auto', or no address to start Ray here"
        )
    try:
        with socket.create_connection((host.strip("[]"), int(port_s)), CONNECT_TIMEOUT_S):
            pass
    except OSError as e:
        raise SimViewError(
            f"--ray {address}: cannot reach a Ray cluster there ({e.strerror or e}); start one "
            "with `ray start --head` on that node, or leave out the address to run Ray here"
        ) from None


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# ------------------------------------------------------------------------ the tasks' bodies
# Module-level functions so that Ray ships them by reference; each runs one stage in a fresh
# StageCache over the shared work directory and returns (its output, its timing rows).


def _in_task(
    threads: int, work: Path, body: Callable[[StageCache], Any]
) -> tuple[Any, list[dict[str, Any]]]:
    import torch  # the stages import torch anyway; the thread count decides float sums

    torch.set_num_threads(threads)
    cache = StageCache(work, Timings(), _stderr)
    return body(cache), cache.timings.rows


def _explore(threads: int, work: Path, home: HomeSource, job: HomeJob) -> Any:
    return _in_task(threads, work, lambda c: stages.explore(home, c, job.cfg.explore))


def _queries(threads: int, work: Path, home: HomeSource, job: HomeJob, obs: Path) -> Any:
    return _in_task(threads, work, lambda c: stages.queries(home, c, job.cfg.queries, obs))


def _split(threads: int, work: Path, home: HomeSource, seed: int, obs: Path) -> Any:
    return _in_task(threads, work, lambda c: stages.split(home, c, seed, obs))


def _register(
    threads: int,
    work: Path,
    home: HomeSource,
    name: str,
    spec: str | None,
    obs: Path,
    qdir: Path | None,
    stage: str,
    ckpt: Path | None,
) -> Any:
    def body(c: StageCache) -> Path:
        pool = read_pool(qdir) if qdir is not None else None
        s = checkpoint_spec(ckpt) if ckpt is not None else spec
        assert s is not None
        return stages.register(home, c, name, s, obs, pool, stage)

    return _in_task(threads, work, body)


def _finetune(
    threads: int,
    work: Path,
    home: HomeSource,
    job: HomeJob,
    backbone: str,
    preset: str,
    seed: int,
    train: Path,
    tag: str,
) -> Any:
    return _in_task(
        threads,
        work,
        lambda c: stages.finetune(home, c, job.cfg.finetune, backbone, preset, seed, train, tag),
    )


def _episodes(
    threads: int, work: Path, home: HomeSource, job: HomeJob, obs: Path, qdir: Path
) -> Any:
    return _in_task(threads, work, lambda c: stages.episodes(home, c, job.cfg.nav, obs, qdir))


def _navigate(
    threads: int,
    work: Path,
    home: HomeSource,
    job: HomeJob,
    name: str,
    mem_dir: Path,
    ep_dir: Path,
    verify: bool,
    *after: Any,
) -> Any:
    return _in_task(
        threads,
        work,
        lambda c: stages.navigate(home, c, job.cfg.verify, name, mem_dir, ep_dir, verify),
    )


def _home(threads: int, work: Path, job: HomeJob, i: int, *after: Any) -> Any:
    """The home's pass of the sequential code (``after``: the stage tasks it waits for)."""
    return _in_task(threads, work, lambda c: job.home(i, c))


# ------------------------------------------------------------------------ the runner


@dataclass
class RayRunner:
    """Runs an evaluation's homes as Ray tasks (a :data:`simview.eval.run.HomeRunner`).

    Use :meth:`connect` to build one: it joins (or starts) the Ray instance before anything is
    written, so that a bad address fails with one line and nothing half-done.

    Attributes:
        cpus_per_task: CPUs each heavy task declares, and its torch thread count.
        gpus_per_task: GPUs each model stage (register, fine-tune, the home pass) declares
            (0 on a cluster without GPUs).
        address: the cluster's address, or None for an instance started here.
    """

    cpus_per_task: int
    gpus_per_task: float = 0.0
    address: str | None = None
    submitted: list[str] = field(default_factory=list)
    _fns: dict[Any, Any] = field(default_factory=dict, repr=False)

    @classmethod
    def connect(cls, address: str | None, cpus_per_task: int | None = None) -> RayRunner:
        """Join the Ray cluster at ``address`` (None: start Ray on this machine).

        Args:
            address: ``HOST:PORT`` of a head node, ``auto``, or None.
            cpus_per_task: CPUs (and torch threads) per heavy task; default: this process's
                torch thread count, at most the largest node's CPUs. The same count as the
                sequential run gives the same floats.

        Raises:
            SimViewError: Ray missing, the address unreachable or not a Ray cluster, or more
                CPUs per task than any node has.
        """
        import torch  # for the thread count of the sequential run

        ray = ray_module()
        if address is not None:
            check_address(address)
        if not ray.is_initialized():
            try:
                if address is None:
                    ray.init(
                        num_cpus=os.cpu_count() or 1,
                        include_dashboard=False,
                        object_store_memory=LOCAL_OBJECT_STORE,
                        configure_logging=False,
                    )
                else:
                    ray.init(address=address, configure_logging=False)
            except (ConnectionError, RuntimeError, ValueError) as e:
                first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise SimViewError(
                    f"--ray {address or '(local)'}: Ray did not start ({first})"
                ) from None
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        node_cpus = max(int(n["Resources"].get("CPU", 0)) for n in nodes) if nodes else 0
        node_gpus = max(float(n["Resources"].get("GPU", 0)) for n in nodes) if nodes else 0.0
        want = cpus_per_task or min(torch.get_num_threads(), max(node_cpus, 1))
        if want > node_cpus:
            raise SimViewError(
                f"--ray-cpus {want}: no node of the Ray cluster has that many CPUs "
                f"(largest: {node_cpus}); ask for at most {node_cpus}"
            )
        gpus = 1.0 if node_gpus >= 1 else 0.0
        log.info(
            "Ray %s: %d CPUs on the largest node, %s GPUs; %d CPUs per task",
            address or "local",
            node_cpus,
            node_gpus,
            want,
        )
        return cls(cpus_per_task=want, gpus_per_task=gpus, address=address)

    def _remote(self, fn: Callable[..., Any], name: str, *, cpus: int, gpus: float) -> Any:
        ray = ray_module()
        self.submitted.append(name)
        if fn not in self._fns:
            self._fns[fn] = ray.remote(fn)
        return self._fns[fn].options(
            num_cpus=cpus, num_gpus=gpus, num_returns=2, name=name, max_retries=0
        )

    def submit_home(self, job: HomeJob, i: int, work: Path) -> tuple[Any, list[Any]]:
        """Submit every stage task of home ``i`` and its home pass.

        Returns:
            (the home pass's result ref, the timing-row refs of every task).
        """
        home, cfg = job.sources[i], job.cfg
        t, g = self.cpus_per_task, self.gpus_per_task
        tag = safe_name(home.name)
        rows: list[Any] = []
        deps: list[Any] = []

        def task(
            fn: Callable[..., Any], stage: str, *args: Any, cpus: int = t, gpus: float = 0.0
        ) -> Any:
            out, r = self._remote(fn, f"{tag}:{stage}", cpus=cpus, gpus=gpus).remote(
                cpus, work, *args
            )
            rows.append(r)
            deps.append(out)
            return out

        obs = task(_explore, "explore", home, job)
        qdir = task(_queries, "queries", home, job, obs)
        split_dir = obs
        if cfg.ari.needed:
            split_dir = task(_split, "split", home, cfg.ari.split_seed, obs, cpus=1)
        mem: dict[str, Any] = {}  # method key → its first memory's directory (ref)
        for p in job.run_plans:
            if p.kind != "simview":
                mem[p.key] = task(
                    _register, "register", home, p.key, p.spec, obs, qdir, "register", None,
                    gpus=g,
                )  # fmt: skip
        preset = cfg.finetune.preset
        for p in job.run_plans:
            if p.kind != "simview":
                continue
            assert preset is not None
            reuse = cfg.ari.reuse_main and preset in cfg.ari.presets and cfg.ari.needed
            train = split_dir if reuse else obs
            for k in range(cfg.n_finetune_runs):
                seed = cfg.finetune.seed + k
                ckpt = task(
                    _finetune, "finetune", home, job, p.spec, preset, seed, train, "", gpus=g
                )
                m = task(
                    _register, "register-simview", home, f"{p.key}-s{seed}", None, obs, qdir,
                    "register-simview", ckpt, gpus=g,
                )  # fmt: skip
                mem.setdefault(p.key, m)
        if cfg.ari.needed:
            self._ari_tasks(job, task, home, obs, split_dir, g)
        if job.n_plans:
            ep = task(_episodes, "episodes", home, job, obs, qdir, cpus=1)
            for nm in job.n_plans:
                key = nm.plan_key if nm.plan_key in mem else None
                if key is None:
                    continue  # the home pass navigates it itself
                mem_dir = _mem_dir(work, home, _first_memory(job, nm.plan_key))
                task(
                    _navigate, "navigate", home, job, nm.key, mem_dir, ep, nm.verify, mem[key],
                    gpus=g if nm.verify else 0.0,
                )  # fmt: skip
        out, r = self._remote(_home, f"{tag}:home", cpus=t, gpus=g).remote(t, work, job, i, *deps)
        rows.append(r)
        return out, rows

    def _ari_tasks(
        self,
        job: HomeJob,
        task: Callable[..., Any],
        home: HomeSource,
        obs: Any,
        split_dir: Any,
        g: float,
    ) -> None:
        """The ARI fine-tunes of presets other than the main one (as ``run._ari`` runs them)."""
        cfg = job.cfg
        pre = {p.spec for p in job.run_plans if p.kind == "pretrained"}
        backbones = [p.spec for p in job.run_plans if p.kind == "simview"] or sorted(pre)
        keys = {p.key for p in job.run_plans}
        for b in backbones:
            for preset in cfg.ari.presets:
                main_key = f"simview-{safe_name(b)}-{preset}"
                if cfg.ari.reuse_main and preset == cfg.finetune.preset and main_key in keys:
                    continue
                if weights_file(b)[0] is None:
                    continue
                ckpt = task(
                    _finetune, "finetune", home, job, b, preset, cfg.finetune.seed, split_dir,
                    "ari-", gpus=g,
                )  # fmt: skip
                task(
                    _register, "register-simview", home, f"ari-{safe_name(b)}-{preset}", None,
                    obs, None, "register-simview", ckpt, gpus=g,
                )  # fmt: skip

    def __call__(
        self, job: HomeJob, cache: StageCache
    ) -> list[tuple[HomeScores, dict[str, dict[str, str]]]]:
        """Every home's tasks at once; (scores, figures) of each home, in order."""
        ray = ray_module()
        submitted = [self.submit_home(job, i, cache.work) for i in range(len(job.sources))]
        cache.say(
            f"Ray: {len(self.submitted)} tasks for {len(job.sources)} homes, "
            f"{self.cpus_per_task} CPUs / {self.gpus_per_task:g} GPUs per task"
        )
        out = []
        for ref, row_refs in submitted:
            for rows in _get(ray, row_refs):
                for r in rows:
                    cache.timings.add(r["home"], r["stage"], r["seconds"], r["cached"])
            out.append(_get(ray, ref))
        return out


def _get(ray: ModuleType, refs: Any) -> Any:
    """``ray.get``; a task's SimViewError comes back as the one line it was."""
    try:
        return ray.get(refs)
    except ray.exceptions.RayTaskError as e:
        cause = getattr(e, "cause", None)
        if isinstance(cause, SimViewError):
            raise SimViewError(str(cause)) from None
        raise


def _first_memory(job: HomeJob, plan_key: str) -> str:
    """The memory name of a method's first model (as ``run._retrieval`` names it)."""
    for p in job.run_plans:
        if p.key == plan_key and p.kind == "simview":
            return f"{p.key}-s{job.cfg.finetune.seed}"
    return plan_key


def _mem_dir(work: Path, home: HomeSource, name: str) -> Path:
    return work / safe_name(home.name) / "memory" / name


def shutdown() -> None:
    """Leave the Ray instance (stops one started here)."""
    ray = ray_module()
    if ray.is_initialized():
        ray.shutdown()
