"""Running a sweep: cases in chunks, in process or on Dask, rows into the results store.

:func:`run_sweep` validates every case, skips those already in ``DIR/results/``
and runs the rest in chunks (``[run] chunk`` cases per task):

* ``workers=0``: in this process, one chunk after the other;
* ``workers=N``: on a :class:`dask.distributed.LocalCluster` of ``N`` worker
  processes (one thread each, on 127.0.0.1, no dashboard), started and stopped here;
* ``scheduler="tcp://host:port"``: on a running Dask cluster.

At most ``window`` tasks per worker thread are in flight (the client holds only
those and the rows not yet written); rows are written as they come back, every
``flush_rows`` rows or ``flush_seconds`` seconds. A case that fails is a row
with ``status = "failed"`` and its error, and the sweep goes on; a task lost with
its worker (after Dask's own retries) writes no rows: a rerun runs its cases.
Inside a task, cases that :func:`pmol.studies.batchable` accepts and that
share their learning filters run as one fleet.
"""

from __future__ import annotations

import os
import socket
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pmol.errors import InputError, OptionalDependencyError, PmolError
from pmol.results import StaticResult
from pmol.scenario import run_scenario
from pmol.studies._batch import batchable, group_key, run_fleet
from pmol.studies._store import METRIC_COLUMNS, ResultStore, column_type, finite_or_none
from pmol.studies._sweep import Case, SweepSpec, build_scenario


def metrics_row(m: Mapping[str, Any]) -> dict[str, Any]:
    """The numbers of a run's ``metrics()`` as one flat row."""
    t = m["target"]
    trials = m.get("trials")
    row = {
        "rms_error_m": t["rms_error_m"],
        # with ILC trials the target's flight is the last trial's: this is the transfer alone
        "rms_error_transfer_m": t["rms_error_m"] if trials is None else trials["rms_error_m"][0],
        "rms_error_without_learning_m": t["rms_error_without_learning_m"],
        "rms_ratio": t["rms_ratio"],
        "rms_error_from_t1_m": t["rms_error_from_t1_m"],
        "max_error_m": t["max_error_m"],
        "max_abs_shift_m": t["max_abs_shift_m"],
        "saturated_samples": t["saturated_samples"],
        "convergence_value": m["convergence"]["value"],
        "convergence_holds": m["convergence"]["holds"],
        "trials": 0 if trials is None else len(trials["rms_error_m"]) - 1,
        "trials_final_rms_m": None if trials is None else trials["rms_error_m"][-1],
        "inverse": ",".join(m["inverse"]),
        "guard_ok": (m.get("guard") or {}).get("target", {}).get("ok"),
        "chatter_rms_m": (m.get("guard") or {}).get("target", {}).get("chatter_rms_m"),
        "n_warnings": len(m["warnings"]),
        "warnings": "\n".join(m["warnings"]),
    }
    for s in m["sources"]:
        row[f"source{s['index']}_rms_error_m"] = s["rms_error_m"]
        row[f"source{s['index']}_weight"] = s["weight"]
    return {k: finite_or_none(v) for k, v in row.items()}


def _error_text(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"[:500]


def _worker_name() -> str:
    if "distributed" in sys.modules:  # inside a Dask worker (never imported just to ask)
        from distributed import get_worker

        try:
            return str(get_worker().address)
        except ValueError:
            pass
    return f"local:{socket.gethostname()}:{os.getpid()}"


def run_chunk(
    base: Mapping[str, Any],
    base_file: str | None,
    cases: Sequence[Case],
    *,
    batch_fleets: bool = True,
    predict: bool = False,
    guard: str = "refuse",
) -> list[dict[str, Any]]:
    """Run cases and return their rows (what a Dask task does); never raises for a case."""
    worker = _worker_name()
    rows: dict[int, dict[str, Any]] = {}
    ready: list[tuple[Case, Any, str]] = []
    for case in cases:
        row = {"case": case.index, "sample": case.sample, "seed": case.seed, **case.params}
        row["worker"] = worker
        rows[case.index] = row
        try:
            sc = build_scenario(base, base_file, case)
            ready.append((case, sc, _key(base, case, sc)))
        except Exception as exc:  # recorded, the sweep goes on
            row.update(status="failed", error=_error_text(exc), batched=False)
    groups: dict[str, list[tuple[Case, Any]]] = {}
    for case, sc, key in ready:
        groups.setdefault(key, []).append((case, sc))
    predictions: dict[str, float | None] = {}
    for key, members in groups.items():
        fleet = batch_fleets and len(members) > 1 and key.startswith("fleet:")
        results = None
        if fleet:
            t0 = time.perf_counter()
            try:
                results = run_fleet([sc for _, sc in members], guard=guard)
            except Exception:  # a shared failure: run them one by one to record each
                results = None
            else:
                per = (time.perf_counter() - t0) / len(members)
                for (case, _), res in zip(members, results, strict=True):
                    row = rows[case.index]
                    row.update(run_time_s=per, batched=True)
                    if isinstance(res, Exception):
                        row.update(status="failed", error=_error_text(res))
                    else:
                        row.update(status="ok", error=None, **metrics_row(res.metrics()))
        if results is None:
            for case, sc in members:
                t0 = time.perf_counter()
                try:
                    res = run_scenario(sc, guard=guard)
                    rows[case.index].update(status="ok", error=None, **metrics_row(res.metrics()))
                except Exception as exc:
                    rows[case.index].update(status="failed", error=_error_text(exc))
                rows[case.index].update(run_time_s=time.perf_counter() - t0, batched=False)
        if predict:
            sc0 = members[0][1]
            pkey = key.split(":", 1)[1]
            if pkey not in predictions:
                predictions[pkey] = _predict(sc0)
            for case, _ in members:
                rows[case.index]["predicted_error_m"] = predictions[pkey]
    return [rows[c.index] for c in cases]


def _key(base: Mapping[str, Any], case: Case, sc: Any) -> str:
    from pmol.studies._overrides import apply_overrides

    k = group_key(apply_overrides(base, case.overrides))
    return ("fleet:" if batchable(sc) else f"single{case.index}:") + k


def _predict(sc: Any) -> float | None:
    from pmol.studies._select import predict_scenario

    try:
        return predict_scenario(sc).predicted_error_m
    except PmolError:
        return None


# -- the client side ----------------------------------------------------------------------------
@dataclass
class SweepOutcome(StaticResult):
    """What a call of :func:`run_sweep` did (:class:`pmol.Result`: ``ok`` when no case
    failed or was lost)."""

    cases: int
    skipped: int
    ran: int
    failed: int
    lost: int
    seconds: float
    startup_seconds: float
    validate_seconds: float
    workers: int
    mode: str

    @property
    def rate(self) -> float:
        """Cases run per second."""
        return self.ran / self.seconds if self.seconds > 0 else float("nan")

    @property
    def warnings(self) -> tuple[str, ...]:
        """Cases that failed or were lost (their errors are in the store)."""
        out = [f"{self.failed} case(s) failed"] if self.failed else []
        return tuple(out + ([f"{self.lost} case(s) lost"] if self.lost else []))

    @property
    def ok(self) -> bool:
        """True when no case failed or was lost."""
        return self.failed == 0 and self.lost == 0

    @property
    def message(self) -> str:
        """One line: the cases run, skipped and failed, and the rate."""
        return (
            f"{self.ran} of {self.cases} case(s) run ({self.skipped} already done), "
            f"{self.failed} failed, {self.lost} lost, {self.rate:.3g} cases/s ({self.mode})"
        )

    def to_dict(self) -> dict:
        """The counts and times."""
        return dict(self.__dict__, rate=self.rate)


class Progress:
    """Cases done, failed, rate and ETA: a bar on a terminal, plain lines otherwise."""

    def __init__(self, total: int, done: int, stream=None, every_s: float = 10.0) -> None:
        self.total, self.start_done = total, done
        self.done, self.failed = done, 0
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.t0 = time.perf_counter()
        self.last = 0.0
        self.every = every_s

    def update(self, ok: int, failed: int) -> None:
        self.done += ok + failed
        self.failed += failed
        now = time.perf_counter()
        if self.tty or now - self.last >= self.every or self.done == self.total:
            self.last = now
            self._show(now)

    def _show(self, now: float) -> None:
        el = now - self.t0
        ran = self.done - self.start_done
        rate = ran / el if el > 0 else 0.0
        eta = (self.total - self.done) / rate if rate > 0 else float("nan")
        eta_s = "--" if eta != eta else f"{int(eta // 60)}m{int(eta % 60):02d}s"
        text = (
            f"{self.done}/{self.total} cases done, {self.failed} failed, "
            f"{rate:.1f} cases/s, ETA {eta_s}"
        )
        if self.tty:
            w = 24
            fill = int(w * self.done / max(self.total, 1))
            self.stream.write(f"\r[{'#' * fill}{'.' * (w - fill)}] {text}\x1b[K")
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(f"pmol sweep: {text}\n")
        self.stream.flush()


def store_for(spec: SweepSpec, out) -> ResultStore:
    """The results store of ``spec`` in ``out`` (its columns and their types)."""
    cols: list[tuple[str, str]] = [("case", "int"), ("sample", "int"), ("seed", "int")]
    for name, values in spec.column_values().items():
        cols.append((name, column_type(values)))
    cols += METRIC_COLUMNS
    for k in range(len(spec.base.get("sources", []))):
        cols += [(f"source{k}_rms_error_m", "float"), (f"source{k}_weight", "float")]
    return ResultStore(out, spec.digest(), cols)


def column_orders(spec: SweepSpec) -> dict[str, list]:
    """Each swept column's values in the sweep file's order, as the results store them."""
    from pmol.studies._store import convert_value

    out = {}
    for name, values in spec.column_values().items():
        kind = column_type(values)
        out[name] = list(dict.fromkeys(convert_value(v, kind) for v in values))
    return out


def _chunks(spec: SweepSpec, todo: list[int], size: int) -> Iterator[list[Case]]:
    for i in range(0, len(todo), size):
        yield list(spec.cases(todo[i : i + size]))


def _client(workers: int | None, scheduler: str | None):
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise OptionalDependencyError("distributed", "sweep", "running a sweep on Dask") from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise InputError(
                "--scheduler", "the address of a running Dask scheduler", scheduler
            ) from exc
        return client, None
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    )
    return Client(cluster), cluster


def run_sweep(
    spec: SweepSpec,
    out,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk: int | None = None,
    progress: bool = True,
    texts: Mapping[str, str] | None = None,
    log: Callable[[str], None] | None = None,
) -> SweepOutcome:
    """Run the cases of ``spec`` not yet in ``out/results`` (see the module doc).

    ``workers``: 0 runs in this process; ``None`` (without ``scheduler``) starts a
    LocalCluster with one worker per CPU.
    """
    say = log or (lambda s: print(s, file=sys.stderr))
    if workers is not None and (isinstance(workers, bool) or workers < 0):
        raise InputError("--workers", "a number of workers >= 0", workers)
    t0 = time.perf_counter()
    distinct = spec.validate()
    tval = time.perf_counter() - t0
    store = store_for(spec, out)
    store.open({"name": spec.name, "cases": spec.n_cases, "seed": spec.seed}, texts)
    done = store.finished()
    todo = [i for i in range(spec.n_cases) if i not in done]
    say(
        f"pmol sweep: {spec.name!r}: {spec.n_cases} cases ({distinct} distinct scenarios "
        f"validated in {tval:.1f} s), {len(done)} already done, {len(todo)} to run"
    )
    size = chunk or spec.run.chunk or 8
    mode = "serial" if workers == 0 and scheduler is None else "dask"
    n_workers = 1
    bar = Progress(spec.n_cases, len(done)) if progress else None
    buffer: list[dict[str, Any]] = []
    last_flush = time.perf_counter()
    counts = {"ran": 0, "failed": 0, "lost": 0}

    def take(rows: list[dict[str, Any]]) -> None:
        nonlocal last_flush
        lost = [r for r in rows if r.get("status") == "lost"]
        counts["lost"] += len(lost)
        buffer.extend(r for r in rows if r.get("status") != "lost")
        bad = sum(r.get("status") != "ok" for r in rows)
        counts["ran"] += len(rows) - len(lost)
        counts["failed"] += bad - len(lost)
        now = time.perf_counter()
        if len(buffer) >= spec.run.flush_rows or now - last_flush >= spec.run.flush_seconds:
            store.append(buffer)
            buffer.clear()
            last_flush = now
        if bar is not None:
            bar.update(len(rows) - bad, bad)

    kw = dict(batch_fleets=spec.run.batch_fleets, predict=spec.run.predict, guard=spec.run.guard)
    t1 = time.perf_counter()
    startup = 0.0
    try:
        if mode == "serial":
            for cases in _chunks(spec, todo, size):
                take(run_chunk(spec.base, spec.base_file, cases, **kw))
        elif todo:
            client, cluster = _client(
                workers if workers is not None else (os.cpu_count() or 1), scheduler
            )
            startup = time.perf_counter() - t1
            try:
                n_workers = max(1, sum(client.nthreads().values()))
                _run_dask(client, spec, todo, size, n_workers * spec.run.window, kw, take)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        store.append(buffer)
        buffer.clear()
    return SweepOutcome(
        cases=spec.n_cases,
        skipped=len(done),
        ran=counts["ran"],
        failed=counts["failed"],
        lost=counts["lost"],
        seconds=time.perf_counter() - t1,
        startup_seconds=startup,
        validate_seconds=tval,
        workers=n_workers,
        mode=mode,
    )


def _run_dask(client, spec, todo, size, window, kw, take) -> None:
    from distributed import as_completed

    chunks = _chunks(spec, todo, size)
    pending: dict[Any, list[Case]] = {}

    def submit() -> Any | None:
        cases = next(chunks, None)
        if cases is None:
            return None
        fut = client.submit(run_chunk, spec.base, spec.base_file, cases, pure=False, **kw)
        pending[fut] = cases
        return fut

    ac = as_completed([f for f in (submit() for _ in range(window)) if f is not None])
    for fut in ac:
        cases = pending.pop(fut)
        try:
            rows = fut.result()
        except Exception as exc:  # the task itself died (e.g. its worker was killed)
            rows = [
                {
                    "case": c.index,
                    "sample": c.sample,
                    "seed": c.seed,
                    **c.params,
                    "status": "lost",
                    "error": _error_text(exc),
                    "worker": "?",
                }
                for c in cases
            ]
        del fut
        take(rows)
        nxt = submit()
        if nxt is not None:
            ac.add(nxt)
