"""``inspect``: what a log holds and which canonical channels resolve, without estimating.

Works with no config at all: then it lists the raw messages (CAN ids, with names when a
database is given), topics or columns, with counts, rates, time spans and the longest gaps.
With a config it also resolves every ``[channels]`` entry (or says why not, with the nearest
names the log has).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from filters.errors import ClockJumpError, LogError, MissingChannelError

from formats.config import SideslipConfig
from formats.importer import import_log, log_kind, log_start_unix_s


@dataclass
class InspectEntry:
    """One message (CAN id), topic or column."""

    name: str
    count: int
    first_s: float
    last_s: float
    rate_hz: float
    detail: str = ""
    max_gap_s: float = float("nan")
    max_gap_at_s: float = float("nan")


@dataclass
class InspectReport:
    path: Path
    kind: str
    format: str
    first_s: float
    last_s: float
    entries: list[InspectEntry] = field(default_factory=list)
    signals: list[dict] = field(default_factory=list)
    counts: dict = field(default_factory=dict)
    resolved: dict[str, str] = field(default_factory=dict)
    missing: dict[str, str] = field(default_factory=dict)
    channel_gaps: dict[str, int] = field(default_factory=dict)
    config_path: Path | None = None
    warnings: list[str] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return self.last_s - self.first_s if math.isfinite(self.last_s - self.first_s) else 0.0

    start_time_unix_s: float | None = None   # the first timestamp as Unix time (formats.importer.log_start_unix_s)

    def to_dict(self) -> dict:
        def clean(x):
            if isinstance(x, float) and not math.isfinite(x):
                return None
            return x

        return {
            "path": str(self.path),
            "kind": self.kind,
            "format": self.format,
            "config": str(self.config_path) if self.config_path else None,
            "start_time_unix_s": self.start_time_unix_s,
            "duration_s": self.duration_s,
            "counts": self.counts,
            "entries": [{k: clean(v) for k, v in {
                "name": e.name, "count": e.count, "rate_hz": e.rate_hz,
                "first_s": e.first_s - self.first_s, "last_s": e.last_s - self.first_s,
                "max_gap_s": e.max_gap_s,
                "max_gap_at_s": e.max_gap_at_s - self.first_s if math.isfinite(e.max_gap_at_s) else None,
                "detail": e.detail}.items()} for e in self.entries],
            "signals": [{k: clean(v) for k, v in s.items()} for s in self.signals],
            "resolved": dict(self.resolved),
            "missing": dict(self.missing),
            "channel_gaps": dict(self.channel_gaps),
            "warnings": list(self.warnings),
        }

    def first_steps(self) -> str:
        """Without a sideslip.toml (a log's first contact): nothing resolved, and what to do next."""
        import shlex

        folder = shlex.quote(str(self.path.parent))
        start = (f"start one with `sideslip-cli init {folder}` (--layout for your vehicle) and map its [channels] "
                 f"to the {{}} above, then `sideslip-cli inspect` again to check them")
        if self.kind == "can" and not self.signals:
            return ("no sideslip.toml: nothing resolved, and no CAN database: the ids above are undecoded; "
                    "give --database YOUR.dbc to list their signals, then "
                    + start.format("signals"))
        what = {"can": "signals", "mcap": "topics' fields", "table": "columns"}[self.kind]
        return "no sideslip.toml: nothing resolved; " + start.format(what)

    def to_text(self) -> str:
        lines = [f"{self.path.name}: {self.kind} log ({self.format}), {self.duration_s:.3f} s"]
        if self.start_time_unix_s is not None:
            import datetime

            start = datetime.datetime.fromtimestamp(self.start_time_unix_s, tz=datetime.timezone.utc)
            lines[0] += f", starts {start.isoformat(timespec='milliseconds')}"
        if self.counts:
            lines.append("  " + ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in self.counts.items()))
        label = {"can": "messages", "mcap": "topics", "table": "columns"}[self.kind]
        lines.append(f"{label} ({len(self.entries)}):")
        width = max((len(e.name) for e in self.entries), default=4)
        for e in self.entries:
            span = f"{e.first_s - self.first_s:8.3f} .. {e.last_s - self.first_s:8.3f} s" if e.count else "   (empty)"
            rate = f"{e.rate_hz:8.2f} Hz" if math.isfinite(e.rate_hz) else "       - Hz"
            gap = ""
            if math.isfinite(e.max_gap_s) and math.isfinite(e.rate_hz) and e.rate_hz > 0 and e.max_gap_s > 3.0 / e.rate_hz:
                gap = f"  longest gap {e.max_gap_s:.3f} s at {e.max_gap_at_s - self.first_s:.3f} s"
            lines.append(f"  {e.name:<{width}}  {e.count:8d}  {rate}  {span}{gap}  {e.detail}".rstrip())
        if self.signals:
            lines.append(f"decoded signals ({len(self.signals)}):")
            for s in self.signals:
                rng = (f"{s['min']:.6g} .. {s['max']:.6g}" if s.get("valid") else "no valid sample")
                invalid, short = s["count"] - s["valid"] - s.get("short", 0), s.get("short", 0)
                notes = ([f"{invalid} not available"] if invalid else []) + ([f"{short} in frames too short"] if short else [])
                lines.append(f"  {s['message']}.{s['signal']}  [{s.get('unit') or '-'}]  {rng}"
                             + (f"  ({', '.join(notes)})" if notes else ""))
        if self.config_path is not None:
            lines.append(f"channels (config {self.config_path}):")
            for name, where in self.resolved.items():
                gaps = self.channel_gaps.get(name, 0)
                lines.append(f"  ok       {name}: {where}" + (f"  ({gaps} gaps)" if gaps else ""))
            for name, why in self.missing.items():
                if why != "not mapped in [channels]":
                    lines.append(f"  MISSING  {name}: {why}")
            unmapped = [n for n, why in self.missing.items() if why == "not mapped in [channels]"]
            if unmapped:
                lines.append(f"  not mapped: {', '.join(unmapped)}")
        else:
            lines.append(self.first_steps())
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)


def _inspect_can(path: Path, config: SideslipConfig, report: InspectReport) -> None:
    from formats.can_db import load_databases
    from formats.can_log import scan_can_log

    database = load_databases(config.databases)
    scan = scan_can_log(path, database, summarise_all=bool(database.messages))
    report.format = scan.format
    report.first_s, report.last_s = scan.first_s, scan.last_s
    report.counts = {"frames": scan.frames, "error_frames": scan.error_frames, "remote_frames": scan.remote_frames,
                     "unknown_id_frames": scan.unknown_frames if database.messages else None,
                     "ids": len(scan.ids)}
    if not database.messages:
        report.counts.pop("unknown_id_frames")
    if scan.short_frames:
        report.counts["short_frames"] = scan.short_frames
    for st in sorted(scan.ids.values(), key=lambda s: (s.extended, s.can_id)):
        detail = []
        if st.message:
            detail.append(st.message)
        if st.fd:
            detail.append("FD")
        detail.append("len " + "/".join(str(x) for x in sorted(st.lengths)))
        if st.channels and st.channels != {-1}:
            detail.append("ch " + "/".join(str(x) for x in sorted(st.channels)))
        report.entries.append(InspectEntry(st.label, st.count, st.first_s, st.last_s, st.rate_hz, " ".join(detail),
                                           st.max_gap_s if st.count > 1 else float("nan"), st.max_gap_at_s))
    for (message, signal), ss in scan.signal_stats.items():
        report.signals.append({"message": message, "signal": signal, "unit": ss.unit, "count": ss.count,
                               "valid": ss.valid, "short": ss.short, "min": ss.minimum, "max": ss.maximum})
    report.warnings.extend(scan.warnings)


def _inspect_mcap(path: Path, config: SideslipConfig, report: InspectReport) -> None:
    from formats.mcap_log import scan_mcap_log

    scan = scan_mcap_log(path, time_source=config.mcap_time)
    report.format = f"mcap, profile {scan.profile or '-'}"
    report.first_s, report.last_s = scan.first_s, scan.last_s
    report.counts = {"messages": scan.messages, "topics": len(scan.topics)}
    for topic in scan.topics.values():
        detail = f"{topic.schema} ({topic.encoding})"
        if topic.undecodable:
            detail += f"  UNDECODABLE: {topic.undecodable}"
        elif topic.fields:
            shown = ", ".join(topic.fields[:12])
            detail += f"  fields: {shown}{' ...' if len(topic.fields) > 12 else ''}"
        report.entries.append(InspectEntry(topic.topic, topic.count, topic.first_s, topic.last_s, topic.rate_hz,
                                           detail, topic.max_gap_s if topic.count > 1 else float("nan"),
                                           topic.max_gap_at_s))
    report.warnings.extend(scan.warnings)
    for topic in scan.topics.values():
        if topic.undecodable:
            report.warnings.append(f"topic {topic.topic} cannot be decoded: {topic.undecodable}")


def _inspect_table(path: Path, config: SideslipConfig, report: InspectReport) -> None:
    from formats.table_log import read_table

    table = read_table(path, time_column=config.table_time_column, time_unit=config.table_time_unit,
                       config_path=config.path)
    t = table.time_s
    finite = np.isfinite(t)
    report.format = path.suffix.lstrip(".").lower()
    report.first_s = float(t[finite].min()) if finite.any() else float("nan")
    report.last_s = float(t[finite].max()) if finite.any() else float("nan")
    report.counts = {"rows": table.rows, "columns": len(table.columns),
                     "time_column": f"{table.time_column} ({table.time_unit})"}
    for name, values in table.columns.items():
        ok = np.isfinite(values) & finite
        n = int(ok.sum())
        ts = np.sort(t[ok])
        rate = (n - 1) / (ts[-1] - ts[0]) if n > 1 and ts[-1] > ts[0] else float("nan")
        steps = np.diff(ts)
        gap = float(steps.max()) if steps.size else float("nan")
        gap_at = float(ts[int(np.argmax(steps))]) if steps.size else float("nan")
        detail = f"(header: {table.renamed[name]})" if name in table.renamed else ""
        if n == 0:
            detail = (detail + " no numbers").strip()
        report.entries.append(InspectEntry(name, n, float(ts[0]) if n else float("nan"),
                                           float(ts[-1]) if n else float("nan"), rate, detail, gap, gap_at))
    report.warnings.extend(table.warnings)


def inspect_log(path: Path, config: SideslipConfig | None = None, *, databases=(),
                wheel_radius_m: float | None = None) -> InspectReport:
    """Inventory and channel resolution of one log (``databases`` add CAN databases to the config's)."""
    path = Path(path)
    if not path.is_file():
        raise LogError("log file not found", path=path)
    base = config if config is not None else SideslipConfig.empty()
    if databases:
        from dataclasses import replace

        base = replace(base, databases=tuple(base.databases) + tuple(Path(d) for d in databases))
    kind = log_kind(path)
    report = InspectReport(path=path, kind=kind, format="", first_s=float("nan"), last_s=float("nan"),
                           config_path=config.path if config is not None else None)
    {"can": _inspect_can, "mcap": _inspect_mcap, "table": _inspect_table}[kind](path, base, report)
    report.start_time_unix_s = log_start_unix_s(path, kind, report.first_s, base)
    if config is not None and config.channels:
        try:
            aligned = import_log(path, base, wheel_radius_m=wheel_radius_m, require_channels=False)
        except (MissingChannelError, ClockJumpError) as exc:  # inspect shows what a run would refuse
            report.warnings.append(str(exc))
        else:
            report.resolved = dict(aligned.resolution)
            report.missing = dict(aligned.missing)
            report.channel_gaps = {c: i["gaps"] for c, i in aligned.stats.get("channels", {}).items() if i["gaps"]}
            report.warnings.extend(w for w in aligned.warnings if w not in report.warnings)
    return report
