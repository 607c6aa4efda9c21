"""The default dataset: synthetic sequences written in ESD's on-disk layout, generated once.

``root/ESD-1/<condition>/events/left.mat`` holds the known-object sequences
(types 1–10), ``root/ESD-2/<condition>/events/left.mat`` the unknown-object ones
(types 11–15 written as 1–5, as real ESD-2 numbers its own objects, so the ESD
reader's offset maps them back), and ``root/synthetic_spec.json`` records the
spec, the generator version and every sequence. The JSON is written last: its
presence with a matching spec and all files in place means the dataset is
complete, and :func:`ensure_dataset` returns at once.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import os
import shutil
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .generator import GENERATOR_VERSION, HEIGHTS_CM, LIGHTINGS, MOTIONS, NOISE_HZ, SPEEDS, condition_name, simulate
from .objects import KNOWN_TYPES, UNKNOWN_TYPES

log = logging.getLogger("gmnn.data")

SPEC_FILE = "synthetic_spec.json"
PARTS = {"ESD-1": KNOWN_TYPES, "ESD-2": UNKNOWN_TYPES}
ESD2_WRITE_OFFSET = 10  # types 11–15 are stored as 1–5 in ESD-2
_T0_NS = 1_650_000_000 * 10 ** 9  # a ROS-clock-like epoch in ns, as real ESD files carry
_CALIBRATION = ("contrast", "texture", "shading")  # spec fields passed to simulate() when set


@dataclass(frozen=True)
class SyntheticDatasetSpec:
    """What the synthetic dataset holds. Any change of a field regenerates it.

    ESD-1 (training/validation, known objects) gets ``n_train`` sequences, ESD-2
    (test, unknown objects) ``n_test``; each sequence lasts ``duration_s``.
    Conditions cycle through the shuffled full factorial of ``speeds`` ×
    ``motions`` × ``lightings`` × ``heights_cm`` (36 combinations by default, so
    ESD-1 holds each once); the object count is drawn uniformly from the
    inclusive range ``n_objects_train`` / ``n_objects_test``.
    """

    n_train: int = 36
    n_test: int = 12
    duration_s: float = 1.0
    seed: int = 0
    n_objects_train: Tuple[int, int] = (2, 10)
    n_objects_test: Tuple[int, int] = (2, 5)
    speeds: Tuple[float, ...] = SPEEDS
    motions: Tuple[str, ...] = MOTIONS
    lightings: Tuple[str, ...] = LIGHTINGS
    heights_cm: Tuple[int, ...] = HEIGHTS_CM
    noise_hz_good: Tuple[float, float] = NOISE_HZ["good"]  # background activity per pixel, drawn per sequence
    noise_hz_low: Tuple[float, float] = NOISE_HZ["low"]
    # calibration knobs of the generator (generator.CONTRAST / TEXTURE / SHADING): scales of every class's
    # own contrast and prints, the light's log gradient across an object; None = the calibrated value
    contrast: Optional[float] = None
    texture: Optional[float] = None
    shading: Optional[float] = None

    def __post_init__(self):
        for name in ("n_objects_train", "n_objects_test", "speeds", "motions", "lightings", "heights_cm",
                     "noise_hz_good", "noise_hz_low"):
            v = getattr(self, name)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__iter__"):
                raise ValueError(f"SyntheticDatasetSpec.{name}: expected a list, got {v!r}")
            object.__setattr__(self, name, tuple(v))  # YAML gives lists; keep one canonical form
        for name in ("n_train", "n_test", "seed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"SyntheticDatasetSpec.{name}: expected an integer >= 0, got {v!r}")
        if self.n_train + self.n_test < 1:
            raise ValueError("SyntheticDatasetSpec: n_train + n_test must be at least 1")
        if not (0 < float(self.duration_s) <= 60):
            raise ValueError(f"SyntheticDatasetSpec.duration_s: expected seconds in (0, 60], got {self.duration_s!r}")
        for name in ("n_objects_train", "n_objects_test"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not 0 <= int(lo_hi[0]) <= int(lo_hi[1]) <= 20:
                raise ValueError(f"SyntheticDatasetSpec.{name}: expected (min, max) with 0 <= min <= max <= 20, "
                                 f"got {lo_hi!r}")
        for name, allowed in (("motions", MOTIONS), ("lightings", LIGHTINGS)):
            bad = [v for v in getattr(self, name) if v not in allowed]
            if bad or not getattr(self, name):
                raise ValueError(f"SyntheticDatasetSpec.{name}: expected a non-empty list from {allowed}, "
                                 f"got {getattr(self, name)!r}")
        for name in ("noise_hz_good", "noise_hz_low"):
            lo_hi = getattr(self, name)
            if len(lo_hi) != 2 or not 0 <= float(lo_hi[0]) <= float(lo_hi[1]) <= 100:
                raise ValueError(f"SyntheticDatasetSpec.{name}: expected (min, max) Hz with 0 <= min <= max <= 100, "
                                 f"got {lo_hi!r}")
        for name in _CALIBRATION:
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 2):
                raise ValueError(f"SyntheticDatasetSpec.{name}: expected null (the calibrated value) or a number "
                                 f"in [0, 2], got {v!r}")
        if not self.speeds or any(not 0.01 <= float(s) <= 3 for s in self.speeds):
            raise ValueError(f"SyntheticDatasetSpec.speeds: expected speeds in m/s within 0.01–3, got {self.speeds!r}")
        if not self.heights_cm or any(not 30 <= float(h) <= 200 for h in self.heights_cm):
            raise ValueError(f"SyntheticDatasetSpec.heights_cm: expected heights in cm within 30–200, "
                             f"got {self.heights_cm!r}")

    def to_json(self) -> Dict[str, Any]:
        # knobs left at None are omitted, so datasets written before the knobs existed stay valid
        d = {k: v for k, v in asdict(self).items() if not (k in _CALIBRATION and v is None)}
        return json.loads(json.dumps(d))

    def calibration(self) -> Dict[str, float]:
        """The generator knobs this spec sets (keyword arguments of ``simulate``)."""
        return {k: float(getattr(self, k)) for k in _CALIBRATION if getattr(self, k) is not None}


DEFAULT_DATASET = SyntheticDatasetSpec()


def plan_sequences(spec: SyntheticDatasetSpec) -> List[Dict[str, Any]]:
    """Every sequence of the dataset: part, folder name, seed, conditions (deterministic in spec.seed)."""
    combos = list(itertools.product(spec.speeds, spec.motions, spec.lightings, spec.heights_cm))
    knobs = spec.calibration()
    calibration = {"calibration": knobs} if knobs else {}
    jobs = []
    for part_id, (part, n, n_range) in enumerate((("ESD-1", spec.n_train, spec.n_objects_train),
                                                  ("ESD-2", spec.n_test, spec.n_objects_test))):
        rng = np.random.default_rng([spec.seed, part_id])
        order: List[int] = []
        while len(order) < n:  # each pass through the factorial in a fresh random order
            order += list(rng.permutation(len(combos)))
        for i in range(n):
            speed, motion, lighting, height = combos[order[i]]
            n_obj = int(rng.integers(n_range[0], n_range[1] + 1))
            noise = float(rng.uniform(*(spec.noise_hz_good if lighting == "good" else spec.noise_hz_low)))
            seed = int(np.random.SeedSequence([spec.seed, part_id, i]).generate_state(1)[0])
            jobs.append({
                "part": part, "index": i, "seed": seed,
                "condition": condition_name(n_obj, speed, motion, lighting, height, suffix=i),
                "conditions": {"n_objects": n_obj, "lighting": lighting, "motion": motion, "speed": float(speed),
                               "height_cm": height},
                "object_types": list(PARTS[part]),
                "noise_rate_hz": round(noise, 4),
                **calibration,
            })
    return jobs


def _relative_file(job) -> str:
    return f"{job['part']}/{job['condition']}/events/left.mat"


def _generate_one(args) -> Dict[str, Any]:
    job, out_root, duration_s = args
    from gmnn.data.esd import write_esd_mat

    t0 = time.perf_counter()
    c = job["conditions"]
    stream, depth = simulate(job["seed"], n_objects=c["n_objects"], lighting=c["lighting"], motion=c["motion"],
                             speed=c["speed"], height_cm=c["height_cm"], duration_s=duration_s,
                             object_types=job["object_types"], noise_rate_hz=job["noise_rate_hz"],
                             **job.get("calibration", {}))
    if job["part"] == "ESD-2":
        lab = stream.events["label"]
        lab[lab > 0] -= ESD2_WRITE_OFFSET
    stream.meta["condition"] = job["condition"]
    write_esd_mat(Path(out_root) / _relative_file(job), stream, depth=depth, version="5", time_unit="ns",
                  t0_ns=_T0_NS + job["index"] * 60 * 10 ** 9)
    return {**job, "file": _relative_file(job), "n_events": len(stream),
            "n_noise_events": stream.meta["n_noise_events"], "seconds": round(time.perf_counter() - t0, 3),
            "objects_drawn": stream.meta["object_types"]}


def _is_cached(root: Path, spec: SyntheticDatasetSpec) -> bool:
    try:
        rec = json.loads((root / SPEC_FILE).read_text())
    except (OSError, ValueError):
        return False
    if rec.get("spec") != spec.to_json() or rec.get("generator_version") != GENERATOR_VERSION:
        return False
    files = [s.get("file") for s in rec.get("sequences", [])]
    return len(files) == spec.n_train + spec.n_test and all(f and (root / f).is_file() for f in files)


LOCK_FILE = ".synthetic.lock"
_POLL_S = 0.5  # how often a waiting process tries the lock again


class LockError(RuntimeError):
    """Waiting for the dataset's lock would never end: the process holding it started this one."""


def _holder(fh) -> Dict[str, Any]:
    """What the lock file says about the process holding it ({} while none has written it)."""
    try:
        fh.seek(0)
        rec = json.loads(fh.read() or "{}")
    except ValueError:  # half written: read again at the next try
        return {}
    return rec if isinstance(rec, dict) else {}


def _ancestors() -> List[int]:
    """Process ids above this one (/proc's chain of parents; elsewhere the parent only)."""
    out, pid = [], os.getpid()
    for _ in range(64):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
            pid = int(stat.rsplit(")", 1)[1].split()[1])  # field 4, after the command in parentheses
        except (OSError, ValueError, IndexError):
            return out or [os.getppid()]
        if pid <= 0:
            return out
        out.append(pid)
        if pid == 1:  # init (or a container's first process) has no parent here
            return out
    return out


def _check_not_own_parent(lock: Path, holder: Dict[str, Any]) -> None:
    """Refuse to wait for a lock held by a process above this one when this one is a worker
    process (multiprocessing's): the holder waits for its workers (a generator's worker that
    re-runs the generating script, for one), so the wait would never end. A plain subprocess
    of the holder may wait: the holder need not wait for it."""
    import multiprocessing
    import socket

    starting = getattr(multiprocessing.current_process(), "_inheriting", False)  # importing the parent's script
    if multiprocessing.parent_process() is None and not starting:
        return
    pid = holder.get("pid")
    if not isinstance(pid, int) or holder.get("host") != socket.gethostname() or pid not in _ancestors():
        return
    raise LockError(
        f"{lock}: held by process {pid} ({holder.get('command', '?')}), which started this process ({os.getpid()}) "
        "and waits for it, so waiting would never end"
        + ("; this worker is importing the parent's script, whose entry must be guarded with "
           "`if __name__ == \"__main__\":` (gmnn/processes.py)" if starting else ""))


@contextlib.contextmanager
def _locked(root: Path, wait: bool = True):
    """Serialise generators of one root across processes (POSIX advisory lock; no-op elsewhere).
    Yields whether the lock is held (``wait=False``: False at once when another holds it).

    The holder writes its pid, host and command into the lock file; a process waiting for it
    logs who it waits for, and one started by the holder raises :class:`LockError` naming the
    file and the holder instead of waiting forever."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows
        yield True
        return
    import socket
    import sys

    lock = root / LOCK_FILE
    with open(lock, "a+") as fh:
        logged = False
        while True:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not wait:
                    yield False
                    return
                holder = _holder(fh)
                _check_not_own_parent(lock, holder)
                if holder and not logged:
                    log.info("synthetic dataset: waiting for %s, held by process %s on %s (%s)", lock,
                             holder.get("pid"), holder.get("host"), holder.get("command"))
                    logged = True
                time.sleep(_POLL_S)
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                 "command": " ".join(sys.argv)[:200]}))
            fh.flush()
            yield True
        finally:
            with contextlib.suppress(OSError):
                fh.truncate(0)  # an unheld lock names nobody
            fcntl.flock(fh, fcntl.LOCK_UN)


STALE_PATTERNS = (".tmp-*", ".old-*")  # what a killed generation leaves behind


def remove_stale(root: Path) -> List[Path]:
    """Delete what killed generations left in ``root`` (their ``.tmp-*`` / ``.old-*`` folders).
    Call with the lock held: then no live generator owns any of them."""
    stale = sorted(p for pattern in STALE_PATTERNS for p in root.glob(pattern) if p.is_dir())
    for p in stale:
        log.info("synthetic dataset: removing %s, left by an interrupted generation", p)
        shutil.rmtree(p, ignore_errors=True)
    return stale


def _expected_cost(job) -> float:
    c = job["conditions"]
    return c["speed"] * (2.0 if c["motion"] != "linear" else 1.0) + 0.1


def _run_jobs(jobs, out_root: Path, spec, progress: bool, num_workers: int) -> List[Dict[str, Any]]:
    from gmnn.progress import EventProgress

    args = [(j, str(out_root), float(spec.duration_s)) for j in sorted(jobs, key=_expected_cost, reverse=True)]
    done = []
    with EventProgress(len(args), "synthetic ESD", "seq", progress) as bar:
        if num_workers <= 1:
            for a in args:
                done.append(_generate_one(a))
                bar.step(1, done[-1]["n_events"])
        else:
            from gmnn import processes  # never fork: torch threads may run here (gmnn/processes.py)

            try:
                for rec in processes.imap(_generate_one, args, num_workers, ordered=False,
                                          what=f"synthetic dataset {out_root.parent}"):
                    done.append(rec)
                    bar.step(1, rec["n_events"])
            except processes.WorkerDied as exc:  # this process holds the lock: say so, it is the likely cause
                raise processes.WorkerDied(f"{exc}; this process ({os.getpid()}) holds {out_root.parent / LOCK_FILE} "
                                           "meanwhile: a worker that re-runs an unguarded script stops on it "
                                           "(guard the script's entry with `if __name__ == \"__main__\":`)") from None
    return sorted(done, key=lambda r: (r["part"], r["index"]))


def ensure_dataset(root, spec: Optional[SyntheticDatasetSpec] = None, progress: bool = True,
                   num_workers: int = 2) -> Path:
    """Generate the synthetic ESD-layout dataset under ``root`` once; return ``root``.

    Returns at once when ``root/synthetic_spec.json`` matches ``spec`` (default
    :data:`DEFAULT_DATASET`) and every file exists. Otherwise generates into
    ``root/.tmp-…`` (``num_workers`` processes, a tqdm bar when ``progress``) and
    swaps the finished parts in, the spec file last; a folder holding ESD data
    that this function did not write is never touched (FileExistsError). The
    ``.tmp-*`` / ``.old-*`` folders a killed generation left are removed (under the
    lock, so never those of a generation still running).
    """
    spec = DEFAULT_DATASET if spec is None else spec
    if not isinstance(spec, SyntheticDatasetSpec):
        raise TypeError(f"spec: expected a SyntheticDatasetSpec, got {type(spec).__name__}")
    if isinstance(num_workers, bool) or not isinstance(num_workers, (int, np.integer)) or num_workers < 0:
        raise ValueError(f"num_workers: expected an integer >= 0, got {num_workers!r}")
    root = Path(root)
    if _is_cached(root, spec):
        if any(p.is_dir() for pattern in STALE_PATTERNS for p in root.glob(pattern)):
            with _locked(root, wait=False) as held:
                if held:  # else a generator is running: its folder is not stale
                    remove_stale(root)
        return root
    if root.exists() and not root.is_dir():
        raise NotADirectoryError(f"synthetic dataset root {root}: exists and is not a folder")
    foreign = [p for p in PARTS if (root / p).exists()]
    if foreign and not (root / SPEC_FILE).exists():
        raise FileExistsError(f"synthetic dataset root {root}: holds {', '.join(foreign)} without {SPEC_FILE}; "
                              "it looks like real ESD data, which is never overwritten; choose another root")
    root.mkdir(parents=True, exist_ok=True)
    with _locked(root):
        remove_stale(root)  # we hold the lock: any .tmp-* here belongs to a killed generation
        if _is_cached(root, spec):  # another process finished it while we waited
            return root
        jobs = plan_sequences(spec)
        tmp = root / f".tmp-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        try:
            t0 = time.perf_counter()
            records = _run_jobs(jobs, tmp, spec, progress, int(num_workers))
            rec = {"generator_version": GENERATOR_VERSION, "spec": spec.to_json(),
                   "generation_seconds": round(time.perf_counter() - t0, 2), "num_workers": int(num_workers),
                   "sequences": records}
            (tmp / SPEC_FILE).write_text(json.dumps(rec, indent=1))
            old = root / f".old-{uuid.uuid4().hex[:8]}"
            with contextlib.suppress(FileNotFoundError):
                os.remove(root / SPEC_FILE)  # from here on the root reads as incomplete
            old.mkdir()
            for part in PARTS:
                if (root / part).exists():
                    os.replace(root / part, old / part)
                if (tmp / part).exists():
                    os.replace(tmp / part, root / part)
            os.replace(tmp / SPEC_FILE, root / SPEC_FILE)
            shutil.rmtree(old, ignore_errors=True)
            log.info("synthetic dataset: %d sequences in %s (%.1f s)", len(records), root, rec["generation_seconds"])
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return root

