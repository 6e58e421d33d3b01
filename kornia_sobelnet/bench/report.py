r"""``kornia-sobelnet bench report``: the results tables of README.md and docs/results.md, made from result JSON.

The benchmarks write JSON (``bench homography|multiview|speed --out DIR``); ``bench report --import DIR/x.json
--name NAME`` copies one into ``docs/results/NAME.json`` (its ``meta`` and summary, without the per-pair rows), and
``bench report`` rewrites every block between ``<!-- report:TABLE -->`` and ``<!-- /report:TABLE -->`` in the
Markdown files from those files, with the command that made each source under the table. A number in running text
is generated the same way: ``<!-- n:SOURCE:METHOD:SPLIT:KEY -->69.1<!-- /n -->`` is rewritten with that value of
``docs/results/SOURCE.json`` (``A - B``: a difference, ``A / B``: a ratio; ``|FORMAT`` a Python format spec, default
``.1f``; see :func:`inline_value`). ``--check`` changes nothing and fails, naming the block or the inline value,
when a file's text differs from what its JSON gives (a test runs it).
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..feature import default_image_scales

__all__ = ["TABLES", "import_result", "inline_value", "render", "update_files", "REPORT_FILES"]

#: the Markdown files (relative to the repository root) whose report blocks are generated
REPORT_FILES = ("README.md", "docs/results.md", "docs/collections.md", "docs/training.md")


@dataclass(frozen=True)
class Row:
    label: str
    source: str  # docs/results/<source>.json; "{peers}" in a source name is "_peers" for a peer's row, else ""
    method: str
    split: str = "all"  # homography: v / i / all; multiview: scene name
    peer: bool = False  # measured in the peers' run (their networks do not change with our weights)
    tag: str = ""  # "{tag}" in a column's source: this row's own file of that column (its own speed run)
    tag_method: str = ""  # the row's method in its "{tag}" files, where that run named it otherwise

    def src(self, name: str) -> str:
        """The source of a column: ``{peers}`` is ``_peers`` for a peer's row; ``{up}`` is the row's own source
        measured on the upright validation set (``rot_snap_X`` -> ``rot_snap_up_X``); ``{tag}`` the row's tag."""
        return name.format(peers="_peers" if self.peer else "",
                           up=self.source.replace("rot_snap_", "rot_snap_up_", 1), tag=self.tag)


@dataclass(frozen=True)
class Col:
    header: str
    key: str  # summary key; "a/b" joins several with " / "
    source: str | None = None  # another source than the row's (README's test columns)
    split: str | None = None  # another split than the row's (viewpoint / illumination columns)


@dataclass(frozen=True)
class Table:
    rows: tuple[Row, ...] | Callable[[Path], tuple[Row, ...]]  # or rows found under docs/results at render time
    cols: tuple[Col, ...]
    note: str = ""
    precision_col: bool = True


@dataclass
class _Ctx:
    root: Path
    cache: dict = field(default_factory=dict)

    def load(self, name: str) -> dict:
        if name not in self.cache:
            path = self.root / "docs" / "results" / f"{name}.json"
            if not path.is_file():
                raise FileNotFoundError(f"result file {path} is missing (bench report --import ... --name {name})")
            self.cache[name] = json.loads(path.read_text())
        return self.cache[name]


def _lookup(data: dict, method: str, split: str, key: str):
    """The value of ``key`` for ``method`` (and ``split``) in a result file; None where it has none."""
    if "summary" in data:  # homography / multiview
        s = data["summary"].get(method, {}).get(split)
        return None if s is None else s.get(key)
    if "@" in method:  # throughput: rows of (method, mode), the row's method is "method@mode"
        name, mode = method.split("@", 1)
        hits = [r for r in data["rows"] if r["method"] == name and r["mode"] == mode]
        return hits[0].get(key) if hits else None
    if key.count(":") != 2:  # a speed file's key is SIZE:PART:FIELD
        return None
    size, part, k = key.split(":")  # speed: rows of (method, part, size), e.g. 640x480:extract:p90_ms
    hits = [r for r in data["rows"] if r["method"] == method and r["part"] == part and r["size"] == size]
    return hits[0].get(k) if hits else None


def _value(data: dict, method: str, split: str, key: str) -> str:
    v = _lookup(data, method, split, key)
    if "summary" not in data and "@" in method:  # throughput
        return "-" if v is None else f"{v:.2f}" if key != "images" else f"{v}"
    if v is None:
        return "-"
    if isinstance(v, dict):  # a paired difference (bench paired): mean [interval]
        return f"{v['mean']:+.2f} [{v['lo']:+.2f}, {v['hi']:+.2f}]"
    if isinstance(v, int) and not isinstance(v, bool):
        return str(v)
    if key.endswith(("ratio_to_sift", "gmacs")):
        return f"{v:.2f}"
    return f"{v:.0f}" if key in ("kpts", "corrs") else f"{v:.1f}"


def _precision(data: dict, method: str) -> str:
    precisions = data.get("meta", {}).get("desnet_precision", {})
    p = precisions.get(method, precisions.get(method.split("@")[0]))  # "m@sift-count": m's, at fewer keypoints
    return p or "-"


#: The detector's ``score_ratio`` before 0.6.3, the value of every result file that does not record its own.
SCORE_RATIO_BEFORE_0_6_3 = 0.001


def _methods(data: dict) -> list[str]:
    """The methods a result file holds: its summary's keys (homography / multiview) or its rows' (speed)."""
    summary, rows = data.get("summary"), data.get("rows")
    if isinstance(summary, dict):
        return [str(m) for m in summary]
    return [str(r.get("method", "")) for r in rows or [] if isinstance(r, dict)]


def _command_option(data: dict, flag: str) -> str | None:
    """The value of ``flag`` (e.g. ``--score-ratio``) in the command a result file records; None without it."""
    args = str(data.get("meta", {}).get("command") or "").split()
    return args[args.index(flag) + 1] if flag in args[:-1] else None


def _score_ratio(data: dict) -> float | dict[str, float] | None:
    """The SobelNet ``score_ratio`` a result file's methods of ours ran with (None: it has none of ours): the one its
    meta records (since 0.6.7 one per method, the configs' defaults differ), else its command's ``--score-ratio``,
    else :data:`SCORE_RATIO_BEFORE_0_6_3`."""
    if not any(m.startswith("sobelnet") for m in _methods(data)):
        return None
    meta = data.get("meta", {})
    if isinstance(meta.get("score_ratio"), dict):
        return {str(m): float(r) for m, r in meta["score_ratio"].items()}
    if "score_ratio" in meta:
        return float(meta["score_ratio"])
    given = _command_option(data, "--score-ratio")
    return SCORE_RATIO_BEFORE_0_6_3 if given is None else float(given)


def _score_ratio_text(ratio: float | dict[str, float]) -> str:
    """A source line's ``score_ratio``: one number, or the ``sobelnet`` method's (else the first) and the methods that
    ran at another, e.g. ``0.005 (sobelnet-paper 0.01)``."""
    if not isinstance(ratio, dict):
        return f"{ratio:g}"
    main = ratio.get("sobelnet", next(iter(ratio.values())))
    others = [f"{m} {r:g}" for m, r in ratio.items() if r != main]
    return f"{main:g}" + (f" ({', '.join(others)})" if others else "")


def _default_scales(data: dict) -> str | None:
    """The ``image_scales`` of a result file's ``sobelnet`` method (the package default when it ran; None: the file
    has no such method), as ``"0.75,0.5"``: the one its meta records, else its command's ``--image-scales``, else
    ``"1"`` (every default before 0.6.4 extracted at one scale)."""
    if "sobelnet" not in _methods(data):
        return None
    recorded = data.get("meta", {}).get("image_scales")
    if isinstance(recorded, dict) and "sobelnet" in recorded:
        return str(recorded["sobelnet"])
    return _command_option(data, "--image-scales") or "1"


def render(table: Table, ctx: _Ctx) -> str:
    header = ["method"] + [c.header for c in table.cols] + (["DesNet"] if table.precision_col else [])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    sources = []
    rows = table.rows(ctx.root) if callable(table.rows) else table.rows
    for r in rows:
        cells = [r.label]
        for c in table.cols:
            src = r.src(c.source or r.source)
            data = ctx.load(src)
            sources.append(src)
            method = r.tag_method if r.tag_method and "{tag}" in (c.source or "") else r.method
            cells.append(" / ".join(_value(data, method, c.split or r.split, k) for k in c.key.split("/")))
        if table.precision_col:
            cells.append(_precision(ctx.load(r.src(r.source)), r.method))
        lines.append("| " + " | ".join(cells) + " |")
    out = "\n".join(lines) + "\n"
    if table.note:
        out += f"\n{table.note}\n"
    out += "\n```bash\n"
    for src in dict.fromkeys(sources):
        out += _source_lines(ctx.load(src), src)
    return out + "```\n"


def _source_lines(data: dict, src: str) -> str:
    """A table's two lines for one result file: its command, then when and how it ran (version, torch, threads,
    native bf16, the CPU kernels' instruction set where the file records it, the threshold and the default's
    image scales) and the file."""
    meta = data.get("meta", {})
    ratio, scales = _score_ratio(data), _default_scales(data)
    when = f"  # {meta.get('date', '?')}, " + (f"{meta['version']}, " if "version" in meta else "") + \
           f"torch {meta.get('torch', '?')}, {meta.get('threads', '?')} thread(s), " \
           f"native bf16: {'yes' if meta.get('cpu_native_bf16') else 'no'}" + \
           (f", CPU kernels {meta['cpu_capability']}" if meta.get("cpu_capability") else "") + \
           ("" if ratio is None else f", score_ratio {_score_ratio_text(ratio)}") + \
           ("" if scales is None else f", sobelnet at image_scales {scales}") + f" -> docs/results/{src}.json"
    return f"{meta.get('command') or '(command not recorded)'}\n{when}\n"


def _blocks(text: str) -> list[tuple[str, int, int]]:
    return [(m.group(1), m.end(), text.index(f"<!-- /report:{m.group(1)} -->", m.end()))
            for m in re.finditer(r"<!-- report:([\w-]+) -->\n", text)]


_INLINE = re.compile(r"<!-- n:(.+?) -->(.*?)<!-- /n -->")
_INLINE_AGGREGATES = ("min", "max", "mean", "range")


def _inline_terms(term: str, ctx: _Ctx) -> list[float]:
    """The numbers of one ``SOURCE:METHOD:SPLIT:KEY``; a field written ``[a,b,...]`` stands for each of its entries
    (every combination of the listed fields, in order)."""
    parts = term.split(":", 3)
    if len(parts) != 4:
        raise ValueError(f"inline value {term!r}: expected SOURCE:METHOD:SPLIT:KEY")
    fields = [p[1:-1].split(",") if p.startswith("[") and p.endswith("]") else [p] for p in parts]
    values = []
    for source, method, split, key in itertools.product(*fields):
        data = ctx.load(source)
        v = _lookup(data, method, split, key)
        if v is None and "." in key:  # a paired difference's bound: "mma1.lo"
            base, sub = key.rsplit(".", 1)
            v = _lookup(data, method, split, base)
            v = v.get(sub) if isinstance(v, dict) else None
        elif isinstance(v, dict):  # a paired difference: its mean
            v = v.get("mean")
        number = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
        if number is None:
            raise ValueError(f"inline value {term!r}: docs/results/{source}.json has no number at {method}, "
                             f"{split}, {key} (got {v!r})")
        values.append(number)
    return values


def _inline_term(term: str, ctx: _Ctx) -> float:
    values = _inline_terms(term, ctx)
    if len(values) != 1:
        raise ValueError(f"inline value {term!r}: a list [...] needs min, max, mean or range")
    return values[0]


def inline_value(spec: str, ctx: _Ctx) -> str:
    """The text of an inline value ``<!-- n:SPEC -->...<!-- /n -->``. ``SPEC`` is ``TERM``, ``TERM - TERM``,
    ``TERM / TERM``, or ``min|max|mean|range TERM TERM ...`` (``range``: ``lo-hi``), then optionally ``|FORMAT`` (a format
    spec; default ``.1f``, a ratio's ``.2f``); each ``TERM`` is ``SOURCE:METHOD:SPLIT:KEY`` of
    ``docs/results/SOURCE.json`` (a speed file's ``SPLIT`` is ignored and its ``KEY`` is ``SIZE:PART:FIELD``; a paired
    difference gives its mean, ``KEY.lo`` / ``KEY.hi`` its range); with ``min``, ``max``, ``mean`` and ``range`` a
    field may list several, ``[a,b,c]``.

    Example:
        >>> from pathlib import Path
        >>> ctx = _Ctx(Path("."), {"val": {"summary": {"a": {"all": {"mma3": 84.51}}, "b": {"all": {"mma3": 90.1}}}}})
        >>> inline_value("val:a:all:mma3", ctx), inline_value("val:b:all:mma3 - val:a:all:mma3", ctx)
        ('84.5', '5.6')
        >>> inline_value("val:a:all:mma3 / val:b:all:mma3", ctx), inline_value("val:a:all:mma3|.0f", ctx)
        ('0.94', '85')
        >>> inline_value("range val:[b,a]:all:mma3", ctx), inline_value("max val:a:all:mma3 val:b:all:mma3", ctx)
        ('84.5-90.1', '90.1')
        >>> inline_value("mean val:[a,b]:all:mma3|.2f", ctx)
        '87.31'
        >>> ctx.cache["p"] = {"summary": {"r": {"all": {"mma1": {"mean": 1.02, "lo": 0.7, "hi": 1.37}}}}}
        >>> inline_value("p:r:all:mma1|+.1f", ctx), inline_value("p:r:all:mma1.lo", ctx)
        ('+1.0', '0.7')
    """
    body, _, fmt = spec.strip().partition("|")
    words = body.split()
    agg = words[0] if words and words[0] in _INLINE_AGGREGATES else None
    if agg and len(words) >= 2:
        values = [v for t in words[1:] for v in _inline_terms(t, ctx)]
    elif len(words) == 3 and words[1] in "-/":
        a, b = _inline_term(words[0], ctx), _inline_term(words[2], ctx)
        if words[1] == "/" and b == 0:
            raise ValueError(f"inline value {spec!r}: division by zero")
        values = [a - b if words[1] == "-" else a / b]
    elif len(words) == 1:
        values = [_inline_term(words[0], ctx)]
    else:
        raise ValueError(f"inline value {spec!r}: expected TERM, TERM - TERM, TERM / TERM or "
                         f"{'|'.join(_INLINE_AGGREGATES)} TERM ..., then |FORMAT")
    fmt = fmt.strip() or (".2f" if len(words) == 3 and words[1] == "/" else ".1f")
    try:
        if agg == "range":
            return f"{format(min(values), fmt)}-{format(max(values), fmt)}"
        pick = {"min": min, "max": max, "mean": lambda v: sum(v) / len(v)}.get(agg, lambda v: v[0])
        return format(pick(values), fmt)
    except ValueError as e:
        raise ValueError(f"inline value {spec!r}: bad format {fmt!r} ({e})") from None


def _fill_inline(text: str, rel: str, ctx: _Ctx, changed: list[str]) -> str:
    """``text`` with every inline value rewritten; the ones that change are appended to ``changed``."""
    def fill(m: re.Match) -> str:
        try:
            value = inline_value(m[1], ctx)
        except (ValueError, FileNotFoundError) as e:
            raise ValueError(f"{rel}:{text.count(chr(10), 0, m.start()) + 1}: {e}") from None
        if value != m[2]:
            changed.append(f"{rel}:n:{m[1].strip()}")
        return f"<!-- n:{m[1]} -->{value}<!-- /n -->"

    return _INLINE.sub(fill, text)


def update_files(root: str | Path, check: bool = False) -> list[str]:
    """Regenerate the report blocks and the inline values of :data:`REPORT_FILES` under ``root``; return those that
    changed (with ``check``: that would change; nothing is written)."""
    root = Path(root)
    ctx = _Ctx(root)
    changed = []
    for rel in REPORT_FILES:
        path = root / rel
        text = path.read_text()
        new = text
        for name, start, end in reversed(_blocks(text)):
            if name not in TABLES:
                raise ValueError(f"{rel}: unknown report block {name!r}; known: {', '.join(TABLES)}")
            body = render(TABLES[name], ctx)
            if new[start:end] != body:
                changed.append(f"{rel}:{name}")
                new = new[:start] + body + new[end:]
        new = _fill_inline(new, rel, ctx, changed)
        if new != text and not check:
            path.write_text(new)
    return changed


def import_result(src: str | Path, name: str, root: str | Path) -> Path:
    """``docs/results/<name>.json`` from a benchmark's JSON: its meta and summary (per-pair rows dropped)."""
    data = json.loads(Path(src).read_text())
    keep = {k: v for k, v in data.items() if k != "pairs"}
    if "summary" in keep:
        for by_split in keep["summary"].values():
            for s in by_split.values():
                s.pop("mma_curve", None)
    out = Path(root) / "docs" / "results" / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(keep, indent=1, sort_keys=True) + "\n")
    return out


# --------------------------------------------------------------------------------------------------- the tables
#: our rows whose networks are the default configuration's (re-measured with every new weight file or default: the
#: untrained baseline is the default's architecture) and the `fast` configuration's; every other row (the `paper`
#: configuration, the peers) comes from the peers' run of the same benchmark
_OURS = ("sobelnet", "sobelnet-lite-bf16", "sobelnet-bf16-vs-fp32", "sobelnet-ms", "sobelnet@sift-count",
         "sobelnet-ms@sift-count", "sobelnet-random", "sobelnet-fast", "sobelnet-rot", "sobelnet-ms-budget",
         "sobelnet-one-scale", "sobelnet-one-scale@sift-count")


def _rows(source: str, pairs: tuple[tuple[str, str], ...], fast: bool = False, budget: str = "") -> tuple[Row, ...]:
    """Rows of ``pairs`` from ``source``; ``fast``: with the `fast` configuration's row (its own run of the benchmark,
    ``<source>_fast``) after the default's bf16 row; ``budget``: then the default's networks at
    ``image_scales=(0.7071, 0.5)`` (``sobelnet-ms-budget``, from the results file ``budget``)."""
    rows = tuple(Row(label, source, m, peer=m not in _OURS) for label, m in pairs)
    own = source.replace("{peers}", "") + "{tag}"
    extra = ((Row("`fast` configuration (the 0.1-0.5 default)", own, "sobelnet-fast", tag="_fast"),) if fast else ()) + (
        (Row(_BUDGET_LABEL, budget, "sobelnet-ms-budget"),) if budget else ())
    return rows[:2] + extra + rows[2:]


_BUDGET_LABEL = "`lite`, `image_scales=(0.7071, 0.5)`"
#: the default's image scales as the labels print them, "(0.84, 0.5)": read from the package, never typed
_DEFAULT_SCALES = str(default_image_scales())
_DEFAULT_LABEL = f"**default** (`lite`, `image_scales={_DEFAULT_SCALES}`)"
_ONE_SCALE_LABEL = "`lite`, `image_scales=(1.0,)` (one scale: the default to 0.6.3)"
_COARSER_LABEL = "`lite`, `image_scales=(1.0, 0.7071)` (full resolution + a coarser scale)"
_COARSE_DESC_LABEL = ("`lite`, `image_scales=(1.0, 0.7071)`, `describe_scale=0.7071` (found there, described on the "
                      "image at 0.7071 and 0.5)")
_OURS_AND_PEERS = (
    (_DEFAULT_LABEL, "sobelnet"),
    ("default, DesNet in bf16", "sobelnet-lite-bf16"),
    (_ONE_SCALE_LABEL, "sobelnet-one-scale"),
    ("`paper` configuration", "sobelnet-paper"),
    ("untrained (both networks random, seed 0)", "sobelnet-random"),
    ("OpenCV RootSIFT", "sift"),
    ("OpenCV ORB", "orb"),
    ("XFeat", "xfeat"),
    ("ALIKED-t16", "aliked-t16"),
)
_HOMOGRAPHY = (Col("%Rep@3", "rep"), Col("%Loc@1", "loc1"), Col("%M.S@5", "ms"), Col("%MMA@1 / @3 / @5", "mma1/mma3/mma5"),
               Col("H@1 / @3 / @5", "h1/h3/h5"), Col("viewpoint MMA@1 / @3", "mma1/mma3", split="v"),
               Col("illumination MMA@1 / @3", "mma1/mma3", split="i"), Col("kpts", "kpts"))
_SELECTION = (Col("%M.S@5", "ms"), Col("%MMA@1 / @3", "mma1/mma3"), Col("H@1 / @3", "h1/h3"),
              Col("viewpoint MMA@3", "mma3", split="v"), Col("illumination MMA@3", "mma3", split="i"))



def _shipped(root: Path) -> dict:
    """``docs/results/shipped.json``: the steps of the shipped weights and their runs' state ({} where absent)."""
    path = root / "docs" / "results" / "shipped.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _steps(root: Path, prefix: str) -> list[int]:
    """The steps of the snapshot results ``docs/results/<prefix><step>.json``, in order."""
    return sorted(int(p.stem.rsplit("_", 1)[1]) for p in (root / "docs" / "results").glob(f"{prefix}*.json"))


def _snapshots(root: Path) -> tuple[Row, ...]:
    """The shipped run's snapshots (``docs/results/val_snap_<step>.json``) between its start and the 0.1.x file."""
    shipped = _shipped(root).get("desnet_fast_step")
    return (Row("warm start: the first release's `desnet_fast.pth` (2750 steps)", "val_start", "sobelnet"),
            *(Row(f"**step {n} (shipped)**" if n == shipped else f"step {n}", f"val_snap_{n}", "sobelnet")
              for n in _steps(root, "val_snap_")),
            Row("0.1.x `desnet_fast.pth` (trained on these photos: reference only)", "val_prev", "sobelnet"))


#: The detector thresholds measured on validation for 0.6.3's default (docs/results.md, "The detector's threshold").
_SCORE_RATIOS = (0.0001, 0.001, 0.002, 0.003, 0.005, 0.01, 0.02, 0.03, 0.05)
_CHECK_COLS = (Col("%Rep@3", "rep"), Col("%Loc@1", "loc1"), Col("%M.S@5", "ms"), Col("%MMA@1 / @3", "mma1/mma3"),
               Col("H@1 / @3", "h1/h3"), Col("kpts", "kpts"))
_MULTIVIEW = (Col("AUC@5 / @10 / @20", "auc5/auc10/auc20"), Col("%F-recall", "f_recall"),
              Col("fountain AUC@5", "auc5", split="fountain-P11"), Col("Herz-Jesus AUC@5", "auc5", split="Herz-Jesus-P8"),
              Col("%Inlier", "inlier"), Col("kpts", "kpts"))
def _speed_cols(source: str | None = None, times: str = "640x480 p50 / p90 ms", ratio: str = "x SIFT (p50)"
                ) -> tuple[Col, Col]:
    """The 640x480 extraction columns of a speed source: p50 / p90 ms and the p50 ratio to SIFT in the same run."""
    return (Col(times, "640x480:extract:ms_per_image/640x480:extract:p90_ms", source=source),
            Col(ratio, "640x480:extract:ratio_to_sift", source=source))


def _ratio_runs(a: str, b: str) -> tuple[Col, ...]:
    """The p50 ratio to SIFT at both sizes in two speed runs of the same methods (sources ``a`` and ``b``)."""
    return tuple(Col(f"{size} x SIFT (p50), run {run}", f"{size}:extract:ratio_to_sift", source=src)
                 for size in ("640x480", "1280x960") for run, src in (("a", a), ("b", b)))


_SPEED = (*_speed_cols(),
          Col("SobelNet / DesNet ms", "640x480:SobelNet:ms_per_image/640x480:DesNet:ms_per_image"),
          Col("1280x960 p50 / p90 ms", "1280x960:extract:ms_per_image/1280x960:extract:p90_ms"))
_BUDGET_NOTE = ("Idle, 60 interleaved rounds, 2 threads, 2048 keypoints, NMS 5 (ours); as in every speed run, glibc's "
                "malloc is warmed for the whole process (`perf.warm_malloc`, which `realtime=True` also does).")


def _speed_budget_table(source: str, note: str) -> Table:
    """The speed budget's rows from one ``bench speed`` run (``docs/results/<source>.json``): the default with
    torch's threads and under the thread policy, and SIFT of the same run."""
    return Table((Row("**default**, torch's threads (as `SobelNetDesNet()` runs)", source, "sobelnet-fixed-threads"),
                  Row("default, `realtime=True` (thread policy: the command line)", source, "sobelnet"),
                  Row("OpenCV RootSIFT", source, "sift")), _SPEED, note=note)


_SPEED_ROWS = (("**default** (`lite`, thread policy)", "sobelnet"), ("`fast` configuration", "sobelnet-fast"),
               ("`paper` configuration", "sobelnet-paper"),
               (_ONE_SCALE_LABEL, "sobelnet-one-scale"), (_COARSER_LABEL, "sobelnet-ms"),
               ("OpenCV RootSIFT", "sift"), ("OpenCV ORB", "orb"), ("XFeat", "xfeat"))
#: The candidate ``image_scales`` of the ``lite`` default: (label, validation source and method, tag of its two speed
#: runs, ``speed_scales_<tag>_<a|b>``, where the method is ``sobelnet`` with ``--image-scales``).
_SCALE_SETS = (("`(1.0,)` (the default to 0.6.3)", "val_homography_065", "sobelnet-one-scale", "1"),
               ("`(0.7071, 0.5)` (`sobelnet-ms-budget`)", "val_lite_msb", "sobelnet-ms-budget", "0.7071_0.5"),
               ("**`(0.75, 0.5)` (chosen in 0.6.4)**", "val_scales_0.75_0.5", "sobelnet", "0.75_0.5"),
               *((f"`({a}, {b})`", f"val_scales_{a}_{b}", "sobelnet", f"{a}_{b}")
                 for a, b in (("0.8", "0.5"), ("0.84", "0.5"), ("0.8", "0.6"), ("0.84", "0.6"))),
               ("`(1.0, 0.5)`", "val_lite_ms05", "sobelnet", "1_0.5"),
               ("`(0.6, 0.4)`", "val_scales_0.6_0.4", "sobelnet", "0.6_0.4"),
               ("`(0.75, 0.5, 0.35)`", "val_scales_0.75_0.5_0.35", "sobelnet", "0.75_0.5_0.35"))


def _scale_set_068(tag: str, note: str = "", source: str = "", method: str = "sobelnet") -> tuple[str, str, str, str]:
    """A row of :data:`_SCALE_SETS_068` from its speed tag (``"0.84_0.5"``): the label is the set as Python writes
    it (bold for the package's default), then ``note``; the validation source is ``val_scales068_<tag>`` unless
    given."""
    scales = tuple(float(s) for s in tag.split("_"))
    label = f"`{scales}`" + (f" ({note})" if note else "")
    return (f"**{label}**" if scales == default_image_scales() else label), source or f"val_scales068_{tag}", method, tag


#: 0.6.8's re-check of the candidate sets with 0.6.7's networks at lite's score_ratio 0.005 (the ``scale_sets_068``
#: table; rule: docs/results/shipped.json ``image_scales_068.rule``): (label, validation source and method, tag of its
#: two speed runs ``speed_scales068_<tag>_<a|b>``). The three sets 0.6.7 ran as methods of its default run
#: (val_homography_067) keep that run.
_SCALE_SETS_068 = tuple(_scale_set_068(*row) for row in (
    ("1", "the default to 0.6.3", "val_homography_067", "sobelnet-one-scale"), ("0.7071_0.5",),
    ("0.75_0.5", "the default of 0.6.4-0.6.7", "val_homography_067"), ("0.8_0.5",),
    ("0.84_0.5", "the default since 0.6.8"), ("0.8_0.6",), ("0.84_0.6",), ("0.9_0.6",), ("1_0.5",), ("0.6_0.4",),
    ("0.75_0.5_0.35",), ("1_0.7071", "`sobelnet-ms`", "val_homography_067", "sobelnet-ms")))

#: 0.6.11's re-check of the sets that held the budget in 0.6.8's speed runs, with 0.6.11's DesNet (the
#: ``scale_sets_0611`` table; rule: docs/results/shipped.json ``image_scales_0611.rule``): validation
#: ``val_scales0611_<tag>``, the speed runs of 0.6.8 (``speed_scales068_<tag>_<a|b>``: the same architecture)
_SCALE_SETS_0611 = tuple(_scale_set_068(tag, note, f"val_scales0611_{tag}") for tag, note in (
    ("1", "the default to 0.6.3"), ("0.6_0.4", ""), ("0.7071_0.5", ""), ("0.75_0.5", "the default of 0.6.4-0.6.7"),
    ("0.8_0.5", ""), ("0.84_0.5", "the default since 0.6.8")))

#: the columns of the scale-set tables: accuracy, then x SIFT p50 / p90 of both speed runs at both sizes
_SCALE_SET_COLS = (Col("%Loc@1", "loc1"), Col("%MMA@1 / @3", "mma1/mma3"), Col("H@3", "h3"),
                   Col("viewpoint MMA@3", "mma3", split="v"), Col("kpts", "kpts"),
                   *(Col(f"{size} x SIFT p50 / p90, run {run}",
                         f"{size}:extract:ratio_to_sift/{size}:extract:p90_ratio_to_sift", source=f"speed{{tag}}_{run}")
                     for run in ("a", "b") for size in ("640x480", "1280x960")))


def _scale_set_rows(sets: tuple, tag_prefix: str, baselines: tuple[Row, ...] = ()) -> tuple[Row, ...]:
    """The rows of candidates timed against the budget (``sets``: (label, validation source, method, speed tag)),
    each with its two speed runs ``speed<tag_prefix><tag>_<a|b>`` (our ``sobelnet`` rows there), then the
    ``baselines`` rows (their speed from the first set's runs, where those timed their method: RootSIFT's 1.00)."""
    first = f"{tag_prefix}{sets[0][3]}"
    return (tuple(Row(label, source, method, tag=f"{tag_prefix}{tag}", tag_method="sobelnet")
                  for label, source, method, tag in sets)
            + tuple(replace(r, tag=first, tag_method=r.method) for r in baselines))


def _scale_set_table(sets: tuple, tag_prefix: str, what: str, baselines: tuple[Row, ...] = ()) -> Table:
    """A table of candidate ``image_scales`` (:func:`_scale_set_rows`); the note says ``what`` ran, then the rule
    that chose."""
    return Table(_scale_set_rows(sets, tag_prefix, baselines), _SCALE_SET_COLS,
                 note=f"Validation benchmark (2048 keypoints, NMS 5, mutual NN, RANSAC 3 px), {what} the highest mean "
                      "of MMA@1, MMA@3 and H@3 among the sets whose p50 and p90 are at most 0.5x SIFT's at both sizes "
                      "in both runs.")


#: the scale sets measured at three validation image sizes (the ``scale_sizes`` table)
_SIZE_CHECKED = ("1", "0.7071_0.5", "0.75_0.5", "1_0.5")
_CONTROL_ROWS = (("default, torch's fixed threads", "sobelnet-fixed-threads"),
                 ("default, one thread", "sobelnet-one-thread"), ("XFeat, one thread", "xfeat-one-thread"),
                 ("XFeat under the default's thread policy", "xfeat-thread-policy"))


#: The rows of the scale-change tables: ours and the peers that show the trend (the ``zoom_*`` summary entries).
_ZOOM_ROWS = ((_DEFAULT_LABEL, "sobelnet"), (_ONE_SCALE_LABEL, "sobelnet-one-scale"),
              (_COARSER_LABEL, "sobelnet-ms"), ("`paper` configuration", "sobelnet-paper"), ("OpenCV RootSIFT", "sift"),
              ("XFeat", "xfeat"), ("ALIKED-t16", "aliked-t16"))


def _zoom_table(source: str) -> Table:
    """MMA@1 / @3 of the geometric pairs of ``source`` by scale change (``bench.homography.ZOOM_BINS``), with each
    bin's pair count: where the gap to RootSIFT is."""
    from .homography import ZOOM_BIN_NAMES

    cols = tuple(Col(f"zoom {b.removeprefix('zoom_')}: %MMA@1 / @3 / pairs", "mma1/mma3/pairs", split=b)
                 for b in ZOOM_BIN_NAMES)
    rows = tuple(Row(label, source, m, peer=m not in _OURS) for label, m in _ZOOM_ROWS)
    return Table(rows, cols, note="Every pair but the illumination ones (the 2048-keypoint runs above), grouped by "
                                  "the scale change at the centre of the first image (`metrics.homography_zoom`, zooming in "
                                  "and out alike; quarter-octave bins); \"-\": a bin without pairs.")


#: The rows of the scale-consistent matching tables: ours and the peers (methods without keypoint scales, XFeat and
#: ALIKED, match by plain mutual nearest neighbours there too).
_SCALE_MNN_ROWS = (*_ZOOM_ROWS[:5], ("OpenCV ORB", "orb"), *_ZOOM_ROWS[5:])


def _scale_mnn_table(mnn: str, scaled: str) -> Table:
    """Plain against scale-consistent mutual nearest neighbours (``bench homography --matcher scale-mnn``): all
    pairs, viewpoint pairs and the largest-zoom bin, each from the run of its matcher."""
    cols = (Col("MNN %MMA@1 / @3 / H@3", "mma1/mma3/h3", source=mnn),
            Col("scale-consistent %MMA@1 / @3 / H@3", "mma1/mma3/h3"),
            Col("viewpoint MMA@3, MNN", "mma3", source=mnn, split="v"),
            Col("viewpoint MMA@3, scale-consistent", "mma3", split="v"),
            Col("zoom 1.68+ MMA@3, MNN", "mma3", source=mnn, split="zoom_1.68+"),
            Col("zoom 1.68+ MMA@3, scale-consistent", "mma3", split="zoom_1.68+"))
    rows = tuple(Row(label, scaled, m, peer=m not in _OURS) for label, m in _SCALE_MNN_ROWS)
    return Table(rows, cols, note="2048 keypoints, NMS 5 (ours), RANSAC 3 px on the matches of the same matcher. "
                                  "Scale-consistent: `kornia_sobelnet.matching.scale_consistent_pairs` with "
                                  "keypoint scales (ours: `extract()[\"scales\"]`; OpenCV: `KeyPoint.size`), "
                                  "tolerance 0.3 octaves; XFeat and ALIKED give no keypoint scale and are matched "
                                  "by plain MNN in both columns.")


def _lite_descriptor_rows(root: Path) -> tuple[Row, ...]:
    """The ``lite`` DesNet's alternatives and its runs' snapshots (``docs/results/val_lite_ds2_<step>.json``; the
    descriptor-teacher run ``val_lite_sddh_<step>``, the stride-16 DesNet ``val_lite_w16_<step>``)."""
    shipped = _shipped(root).get("desnet_lite_step")
    return (Row("0.5.0's `fast` DesNet (every 3x3 layer whole)", "val_lite_s2d2_tfast_900", "sobelnet"),
            Row("`fast` with a 1x1 last layer, step 750", "val_lite_desnet_1x1_750", "sobelnet"),
            Row("four 3x3 layers factored, step 500", "val_lite_ds4_500", "sobelnet")) + tuple(
        Row(f"**`lite`, step {st} (shipped 0.6.1-0.6.5)**" if st == shipped else f"`lite`, step {st}",
            f"val_lite_ds2_{st}", "sobelnet") for st in _steps(root, "val_lite_ds2_")) + tuple(
        Row(f"`lite` step 3000 + ALIKED-n16's descriptors as the teacher (`aliked-n16-sddh`, weight 0.3), step +{st}",
            f"val_lite_sddh_{st}", "sobelnet") for st in _steps(root, "val_lite_sddh_")) + tuple(
        Row(f"stride 16, 128 channels at 1/16 (`w16`), step {st}", f"val_lite_w16_{st}", "sobelnet")
        for st in _steps(root, "val_lite_w16_"))


#: The fine-tuning runs of the ``lite`` DesNet: name -> (what it changes, the option that does it)
_FT_RUNS = {"ftA": ("scale change 0.5-2.0", "`data.transform.scale=[0.5,2.0]`"),
            "ftB": ("the same recipe, a fresh data stream", "`seed=1`"),
            "ftC": ("scale change 0.5-2.0 + the cross-level circle loss", "`model.cross_level=0.6667`")}


def _rule_records(entry: dict) -> list[dict]:
    """A shipped.json rule entry and the rules nested in it (its ``continuation``, that one's ``replacement``...),
    outermost first."""
    out = [entry]
    for key in ("continuation", "replacement"):
        if isinstance(out[-1].get(key), dict):
            out.append(out[-1][key])
    return out


def _step_label(what: str, step: int | str, offset: int = 0) -> str:
    """A snapshot's label: its run's description and its steps past the table's start; a run resumed from a
    checkpoint ``offset`` steps before that start also names its own step."""
    return f"{what}, step +{int(step) - offset}" + (f" (the run's step {step})" if offset else "")


def _run_snapshot_rows(root: Path, start: Row, shipped_key: str | tuple[str, ...], runs: dict[str, str],
                       baselines: tuple[Row, ...] | None = None, prefix: str = "val_lite_",
                       steps: dict[str, list[int]] | None = None,
                       offsets: dict[str, int] | None = None) -> tuple[Row, ...]:
    """``start``, then the snapshots of each fine-tuning run of ``runs`` (name -> its description), found as
    ``docs/results/<prefix><run>_<step>.json`` (only the steps ``steps[run]`` where given), labelled by
    :func:`_step_label` (``offsets[run]``: the run's step at the start, default 0); the one shipped.json
    names (``"<run>_<step>"``, the first ``shipped`` of the ``shipped_key`` entries and the rules nested in them,
    :func:`_rule_records`) in bold; then ``baselines`` (default :data:`_SNAPSHOT_BASELINES`)."""
    entries = [_shipped(root).get(key, {}) for key in ((shipped_key,) if isinstance(shipped_key, str) else shipped_key)]
    shipped = next((rule["shipped"] for entry in entries for rule in _rule_records(entry)
                    if rule.get("shipped")), None)  # None: none shipped

    def label(run: str, st: int) -> str:
        text = _step_label(runs[run], st, (offsets or {}).get(run, 0))
        return f"**{text} (shipped)**" if shipped == f"{run}_{st}" else text

    return (start,) + tuple(Row(label(run, st), f"{prefix}{run}_{st}", "sobelnet")
                            for run in runs for st in _steps(root, f"{prefix}{run}_")
                            if steps is None or st in steps[run]) + (
        _SNAPSHOT_BASELINES if baselines is None else baselines)


_BASELINES_NOTE = ("The last three rows, the same protocol: the untrained networks, the `paper` configuration and "
                   "RootSIFT.")
def _baselines(untrained: str) -> tuple[Row, ...]:
    """The baselines under a validation table: the untrained networks (``sobelnet-random`` of the result file
    ``untrained``, the run of the table's own settings), the paper's networks and recipe, RootSIFT."""
    return (Row("untrained (both networks random, seed 0)", untrained, "sobelnet-random"),
            Row("`paper` configuration", "val_homography_peers", "sobelnet-paper", peer=True),
            Row("OpenCV RootSIFT", "val_homography_peers", "sift", peer=True))


#: the baselines under a snapshot table at 0.6.4-0.6.6's settings
_SNAPSHOT_BASELINES = _baselines("val_homography_066")


def _lite_finetune_rows(root: Path) -> tuple[Row, ...]:
    """The ``lite`` DesNet the fine-tuning runs started from, at the default's two scales (``val_lite_ft_start``),
    then the runs' snapshots (``docs/results/val_lite_ftA_<step>.json``: a wider scale change;
    ``val_lite_ftB_<step>``: the same recipe on a fresh data stream; ``val_lite_ftC_<step>``: ``ftA`` with the
    cross-level circle loss)."""
    start = Row("`desnet_lite.pth` of 0.6.1-0.6.5 (step 4500 of its run), the start of the three runs",
                "val_lite_ft_start", "sobelnet")
    return _run_snapshot_rows(root, start, "desnet_lite_ft_runs",
                              {run: f"{what} ({how})" for run, (what, how) in _FT_RUNS.items()})


def _paired_rows(source: str, against: str, runs: dict[str, str] | None = None,
                 offsets: dict[str, int] | None = None) -> Callable[[Path], tuple[Row, ...]]:
    """The rows of a ``bench paired`` result file (``docs/results/<source>.json``), one per compared snapshot
    (``<run>_<step>``, the run described in ``runs``, name -> description; default what :data:`_FT_RUNS`'s runs
    change; labelled as :func:`_run_snapshot_rows` labels them, ``offsets`` included), in the file's order."""
    runs = {run: what for run, (what, _) in _FT_RUNS.items()} if runs is None else runs

    def rows(root: Path) -> tuple[Row, ...]:
        names = json.loads((root / "docs" / "results" / f"{source}.json").read_text())["summary"]
        return tuple(Row(f"{_step_label(runs[run], st, (offsets or {}).get(run, 0))}, minus {against}", source, n)
                     for n in names for run, st in [n.rsplit("_", 1)])
    return rows


#: the localisation fine-tunes of the ``lite`` SobelNet (0.6.7): name -> its distillation teacher
_LOC_RUNS = {"locA": "teacher: 0.5.0's `fast` SobelNet", "locB": "teacher: the start itself"}


def _lite_localisation_rows(root: Path) -> tuple[Row, ...]:
    """0.6.6's ``lite`` SobelNet at the default's settings (``val_homography_066``), then the snapshots of the
    two localisation fine-tunes (``docs/results/val_lite_loc<A|B>_<step>.json``), the shipped DesNet in every row."""
    start = Row("`sobelnet_lite.pth` of 0.6.0-0.6.6 (step 900 of its run), the start of both runs",
                "val_homography_066", "sobelnet")
    return _run_snapshot_rows(root, start, "sobelnet_lite_loc_runs",
                              {run: f"+ localisation term, {what}" for run, what in _LOC_RUNS.items()})


#: the localisation fine-tunes of the ``lite`` SobelNet from 0.6.7's file (0.6.12): name -> its distillation teacher
_LOC0612_RUNS = {"locC": "teacher: 0.5.0's `fast` SobelNet", "locD": "teacher: the start itself"}


def _lite_localisation_0612_rows(root: Path) -> tuple[Row, ...]:
    """0.6.11's default (``val_homography_0611``: 0.6.7's ``sobelnet_lite.pth``), then the snapshots of the two
    localisation fine-tunes of 0.6.12 (``docs/results/val_lite_loc<C|D>_<step>.json``), 0.6.11's DesNet in every
    row, then the baselines of 0.6.11's default run."""
    start = Row("0.6.11's default: `sobelnet_lite.pth` of 0.6.7 (`locA` step 1000), the start of both runs",
                "val_homography_0611", "sobelnet")
    return _run_snapshot_rows(root, start, "sobelnet_lite_loc_runs_0612",
                              {run: f"+ localisation term, {what}" for run, what in _LOC0612_RUNS.items()},
                              _baselines("val_homography_0611"))


#: the localisation fine-tunes of the ``lite`` SobelNet from 0.6.12's file (0.6.13): name -> what it runs
_LOC0613_RUNS = {"locE": "`locD` resumed from its last checkpoint (teacher: 0.6.7's file, restored from it)",
                 "locF": "from the start, teacher: the start itself, seed 3"}
#: each 0.6.13 run's step at 0.6.12's file: ``locE`` is ``locD`` resumed, so its steps count on from 1500
_LOC0613_OFFSETS = {"locE": 1500}


def _lite_localisation_0613_rows(root: Path) -> tuple[Row, ...]:
    """0.6.12's default (``val_homography_0612``), then the snapshots of the two localisation fine-tunes of 0.6.13
    (``docs/results/val_lite_loc<E|F>_<step>.json``, the steps its rule planned), 0.6.11's DesNet in every row,
    then the baselines of 0.6.12's default run."""
    start = Row("0.6.12's default: `sobelnet_lite.pth` of 0.6.12 (`locD` step 1500), the start of both runs",
                "val_homography_0612", "sobelnet")
    return _run_snapshot_rows(root, start, "sobelnet_lite_loc_runs_0613", _LOC0613_RUNS,
                              _baselines("val_homography_0612"),
                              steps=_shipped(root).get("sobelnet_lite_loc_runs_0613", {}).get("steps"),
                              offsets=_LOC0613_OFFSETS)


#: the ``lite`` DesNet with more factored layers (0.6.14): name -> what it factors
_FACTORED0614_RUNS = {"f46": "layers 4 and 6 factored (0.31 DesNet GMACs at 640x480)",
                      "f4": "layer 4 factored (0.46 GMACs)"}


def _factored_0614_steps(root: Path) -> dict[str, list[int]] | None:
    """The steps the rule ``desnet_lite_factored_runs_0614`` evaluates (``evaluated`` where a run stopped before its
    planned last step, else ``steps``)."""
    rule = _shipped(root).get("desnet_lite_factored_runs_0614", {})
    return rule.get("evaluated") or rule.get("steps")


def _desnet_factored_0614_rows(root: Path) -> tuple[Row, ...]:
    """0.6.12's default (``val_homography_0612``: 0.6.11's DesNet, 0.61 GMACs), then the snapshots of the two runs with
    more factored layers (``docs/results/val_desnet_<f46|f4>_<step>.json``), then the baselines of 0.6.12's
    default run."""
    start = Row("0.6.12's default: `desnet_lite.pth` of 0.6.11 (0.61 GMACs), the start of both runs",
                "val_homography_0612", "sobelnet")
    return _run_snapshot_rows(root, start, "desnet_lite_factored_runs_0614", _FACTORED0614_RUNS,
                              _baselines("val_homography_0612"), prefix="val_desnet_", steps=_factored_0614_steps(root))


#: 0.6.14's ``f46`` run resumed to its planned step (0.6.15): name -> what it runs
_F46_RESUMED = {"f46": "`f46` resumed from its last checkpoint to its planned step"}

#: the rule ``desnet_lite_factored_0615``'s candidates: (label, validation source, speed tag ``speed_0615_<tag>_<a|b>``)
_FACTORED0615_SETS = (
    ("0.6.12's default (`desnet_lite.pth` of 0.6.11, 0.61 GMACs)", "val_homography_0612", "default"),
    (f"{_FACTORED0614_RUNS['f4']}, step +6000 (0.6.14)", "val_desnet_f4_6000", "f4_6000"),
    (f"{_FACTORED0614_RUNS['f46']}, step +6750 (0.6.14)", "val_desnet_f46_6750", "f46_6750"))


def _factored_0615_speed_rows(root: Path) -> tuple[Row, ...]:
    """The rule ``desnet_lite_factored_0615``: the default of 0.6.12-0.6.14 and the two last 0.6.14 snapshots with
    their 0.6.14 validation results, each timed twice by 0.6.15's pipeline (``speed_0615_<tag>_<a|b>``), then
    RootSIFT."""
    sets = tuple((label, source, "sobelnet", tag) for label, source, tag in _FACTORED0615_SETS)
    return _scale_set_rows(sets, "_0615_", (Row("OpenCV RootSIFT", "val_homography_peers", "sift", peer=True),))


def _factored_0614_speed_rows(root: Path) -> tuple[Row, ...]:
    """The default and the last evaluated snapshot of each factored run, each with its two ``bench speed`` runs
    (``speed_factored0614_<default|f46|f4>_<a|b>``), then RootSIFT (its 1.00 from the default's runs)."""
    steps = _factored_0614_steps(root) or {}
    sets = (("0.6.12's default (`desnet_lite.pth` of 0.6.11)", "val_homography_0612", "sobelnet", "default"),
            *((f"{what}, step +{max(steps[run])}", f"val_desnet_{run}_{max(steps[run])}", "sobelnet", run)
              for run, what in _FACTORED0614_RUNS.items() if run in steps))
    return _scale_set_rows(sets, "_factored0614_", (Row("OpenCV RootSIFT", "val_homography_peers", "sift", peer=True),))


#: the fine-tunes of the ``lite`` DesNet at 0.6.8's level ratio (0.6.9): name -> what it runs
_FT068_RUNS = {"ftD": "the cross-level circle loss at 0.6.8's level ratio (`model.cross_level=0.5952`)",
               "ftE": "the control: the shipped ratio (`model.cross_level=0.6667`), the same steps"}


def _lite_finetune_068_rows(root: Path) -> tuple[Row, ...]:
    """0.6.8's default (``val_homography_068``: 0.6.6's DesNet, trained at 0.6.4-0.6.7's level ratio), then the
    snapshots of the two fine-tunes of that DesNet (``docs/results/val_lite_ftD_<step>.json``: at 0.6.8's ratio;
    ``val_lite_ftE_<step>``: the control at the shipped ratio)."""
    start = Row("0.6.8's default: `desnet_lite.pth` of 0.6.6 (`cross_level=0.6667`), the start of both runs",
                "val_homography_068", "sobelnet")
    return _run_snapshot_rows(root, start, "desnet_lite_ft_068_runs", _FT068_RUNS, _BASELINES_068)


#: the baselines under a snapshot table at 0.6.8's settings (the untrained networks of that run)
_BASELINES_068 = _baselines("val_homography_068")


#: the fine-tunes of the ``lite`` DesNet of 0.6.10: name -> what it changes against ``ftD`` (0.6.9, the paper's
#: circle loss: ``gamma = 1``, points 7 px apart), their control
_FT0610_RUNS = {"ftD": "the control: the paper's circle loss (0.6.9's `ftD`)",
                "ftH": "the circle loss at `gamma = 16` (`model.loss.gamma=16`)",
                "ftI": "the circle loss at `gamma = 64` (`model.loss.gamma=64`)",
                "ftJ": "points 3 px apart (`model.sampling.min_distance=3`)",
                "ftK": "points 5 px apart (`model.sampling.min_distance=5`)"}
#: the shipped.json entries of the 0.6.10 runs' rules (a continuation's rule inside its run's entry)
_FT0610_RULES = ("desnet_lite_gamma_runs", "desnet_lite_close_negatives_runs")


def _lite_finetune_0610_rows(root: Path) -> tuple[Row, ...]:
    """0.6.8's default (``val_homography_068``), then the snapshots of the control (``val_lite_ftD_<step>``) and of
    the 0.6.10 runs (``val_lite_<ftH|ftI|ftJ|ftK>_<step>``), all from 0.6.6's DesNet with ``ftD``'s command
    otherwise; the snapshot a rule shipped in bold."""
    start = Row("0.6.8's default: `desnet_lite.pth` of 0.6.6, the start of every run", "val_homography_068",
                "sobelnet")
    return _run_snapshot_rows(root, start, _FT0610_RULES, _FT0610_RUNS, _BASELINES_068)


#: the longer ``gamma = 16`` schedules of the ``lite`` DesNet (0.6.11): name -> what it runs
_FT0611_RUNS = {"ftH": "`ftH` resumed past its step 6000 (the same command, the constant learning rate)",
                "ftL": "warm start from 0.6.10's DesNet, a fresh data stream (`seed=3`), the learning rate "
                       "annealed by a cosine over 6000 steps"}
#: the baselines under the 0.6.11 snapshot table (the untrained networks of 0.6.10's default run)
_BASELINES_0610 = _baselines("val_homography_0610")


def _lite_long_0611_rows(root: Path) -> tuple[Row, ...]:
    """0.6.10's default (``val_homography_0610``: ``ftH`` step 6000), then the snapshots of the two longer
    schedules (``docs/results/val_long_<ftH|ftL>_<step>.json``: ``ftH``'s steps counted from its start,
    ``ftL``'s from its warm start); the snapshot the rule shipped in bold."""
    start = Row("0.6.10's default: `desnet_lite.pth` of 0.6.10 (`ftH` step 6000), the start of both runs",
                "val_homography_0610", "sobelnet")
    rule = _shipped(root).get("desnet_lite_long_runs", {})
    return _run_snapshot_rows(root, start, "desnet_lite_long_runs", _FT0611_RUNS, _BASELINES_0610, "val_long_",
                              rule.get("steps"))


#: ``ftH``'s continuation past step 12000 (its resumed run, lost after step 13500) and the warm start that replaced
#: it: name -> what it runs
_FT0611_CONT_RUNS = {"ftH": "`ftH` resumed past its step 12000 (the run lost before step 15000)",
                     "ftH2": "warm start from 0.6.11's DesNet, a fresh data stream (`seed=4`), the constant "
                             "learning rate"}


def _lite_long_0611_continuation_rows(root: Path) -> tuple[Row, ...]:
    """0.6.11's default (``val_homography_0611``: ``ftH`` step 12000), then the snapshots of its continuation
    (``docs/results/val_long_ftH_<step>.json`` past 12000) and of the warm start that replaced it
    (``val_long_ftH2_<step>``, steps counted on from 12000), then the baselines of 0.6.11's default run."""
    start = Row("0.6.11's default: `desnet_lite.pth` of 0.6.11 (`ftH` step 12000), the start", "val_homography_0611",
                "sobelnet")
    cont = _shipped(root).get("desnet_lite_long_runs", {}).get("continuation", {})
    steps = {"ftH": cont.get("steps", []), "ftH2": cont.get("replacement", {}).get("steps", [])}
    return _run_snapshot_rows(root, start, "desnet_lite_long_runs", _FT0611_CONT_RUNS,
                              _baselines("val_homography_0611"), "val_long_", steps)


def _at_default_0_6_8(rules: str, fixed: str = "0.6.7's `sobelnet_lite.pth`", where: str = "docs/training.md") -> str:
    """The note of a snapshot table at 0.6.8's default settings, ``fixed`` (the network the runs did not train) in
    every row, decided by ``rules`` written before the runs (recorded in ``where``)."""
    return ("Validation benchmark at the default's settings of 0.6.8 (`image_scales=(0.84, 0.5)`, 2048 keypoints, NMS "
            f"5, score_ratio 0.005), {fixed} in every row. {_BASELINES_NOTE} Decided by {rules} "
            f"written before the runs ({where}).")


def _paired_cols(*metrics: tuple[str, str]) -> tuple[Col, ...]:
    """The columns of a ``bench paired`` table: each (label, key) of ``metrics`` as "difference [range]", then the
    pair count."""
    return tuple(Col(f"{what}: difference [95 % range]", key) for what, key in metrics) + (Col("pairs", "pairs"),)


#: the columns of a snapshot table at the default's settings, and what its note says of them (0.6.4-0.6.6's threshold)
def _old_new_speed_table(prefix: str, old: str, new: str, note: str) -> Table:
    """Four speed runs of one change in turn, old a, new a, old b, new b (``<prefix>_<old|new>_<a|b>``), our
    ``sobelnet`` row of each."""
    return Table(tuple(Row(f"{what}, run {run}", f"{prefix}_{tag}_{run}", "sobelnet")
                       for run in ("a", "b") for what, tag in ((old, "old"), (new, "new"))),
                 _SPEED, precision_col=True, note=note)


_SNAPSHOT_COLS = _CHECK_COLS + (Col("viewpoint MMA@1 / @3", "mma1/mma3", split="v"),
                                Col("zoom 1.68+ MMA@1 / @3", "mma1/mma3", split="zoom_1.68+"))
_AT_DEFAULT_0_6_6 = ("Validation benchmark at the default's settings of 0.6.4-0.6.6 (`image_scales=(0.75, 0.5)`, 2048 "
                     "keypoints, NMS 5, score_ratio 0.01)")
_PAIRED_NOTE = ("Each snapshot's validation result minus the start's, pair by pair (the same 200 pairs, the default's "
                "settings), and the 2.5-97.5 % range of the mean difference over 2000 resamplings of the pairs "
                "(`bench paired`)")
_PAIRED_COLS = _paired_cols(("MMA@1", "mma1"), ("MMA@3", "mma3"), ("H@3", "h3"), ("mean of the three", "mean3"))
_MULTIVIEW_PAIRED_COLS = _paired_cols(("AUC@5", "auc5"), ("AUC@10", "auc10"), ("AUC@20", "auc20"),
                                      ("%F-recall", "f_recall"))


def _rotation_snapshots(root: Path) -> tuple[Row, ...]:
    """The rotation runs' snapshots on the rotation validation family (``docs/results/rot_snap_<run>_<step>.json``,
    with ``rot_snap_up_<run>_<step>.json`` the same snapshot on the upright validation set)."""
    found = []
    for path in (root / "docs" / "results").glob("rot_snap_[fp]*_*.json"):
        run, step = path.stem.removeprefix("rot_snap_").rsplit("_", 1)
        found.append((run, int(step)))
    shipped = _shipped(root)
    rows = []
    for run, step in sorted(found):
        method = "sobelnet-paper-rot" if run.startswith("paper") else "sobelnet-rot"
        label = f"`{run}` step {step}"
        if shipped.get(f"desnet_{run}_step") == step:
            label = f"**{label} (shipped)**"
        rows.append(Row(label, f"rot_snap_{run}_{step}", method))
    return tuple(rows)


#: the rotation trade-off: every row from the same run of each benchmark (rotation validation family, upright
#: validation, test, speed)
_ROTATION_ROWS = (
    (f"default (`lite`, upright, `image_scales={_DEFAULT_SCALES}`)", "sobelnet"),
    ("**rotation variant** (`lite` SobelNet, `fast` rotation DesNet, `upright=False`)", "sobelnet-rot"),
    ("`paper` (upright)", "sobelnet-paper"),
    ("`paper`, `upright=False` (the paper's [-90, 90] recipe)", "sobelnet-paper-rot"),
    ("untrained (both networks random, seed 0)", "sobelnet-random"),
    ("OpenCV RootSIFT", "sift"),
    ("OpenCV ORB", "orb"),
    ("XFeat", "xfeat"),
    ("ALIKED-n16", "aliked-n16"),
)
_ROTATION_COLS = (
    Col("rotated %Rep@3", "rep"), Col("rotated %Ori@15", "ori15"), Col("rotated %MMA@1 / @3 / H@3", "mma1/mma3/h3"),
    Col("upright val %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="rot_valup{peers}"),
    Col("test %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="rot_test{peers}"),
    *_speed_cols("rot_speed", "640x480 ms p50 / p90", "x SIFT"),
)

_THROUGHPUT_ROWS = (("**`fast`** (the 0.5.0 default), `extract` (1 decode thread + writer process)",
                     "sobelnet@workers 1"),
                    ("`fast`, 2 decode threads", "sobelnet@workers 2"),
                    ("`fast`, plain loop (decode, extract, write in turn)", "sobelnet@plain loop"),
                    ("`fast`, `--engine ray --workers 2` (local Ray, 1 thread per worker)", "sobelnet@ray 2"),
                    ("OpenCV RootSIFT, plain loop", "sift@plain loop"),
                    ("OpenCV RootSIFT, 1 decode thread + writer process", "sift@workers 1"),
                    ("OpenCV RootSIFT, 2 decode threads", "sift@workers 2"))

_TRAIN_STEP_ROWS = tuple(Row(f"{stage}, `{arch}`" + (", 0.4.0's loss and sampling" if old else ""),
                             "train_step_040" if old else "train_step", f"{stage}@{arch}")
                         for stage in ("detector", "descriptor") for arch in ("fast", "paper") for old in (True, False))

TABLES: dict[str, Table] = {
    "readme": Table(
        _rows("val_homography{peers}", _OURS_AND_PEERS[:8], fast=True),
        (Col("validation %MMA@1 / @3 / H@3", "mma1/mma3/h3"),
         Col("test %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="test_homography{peers}{tag}"),
         Col("test %Rep@3", "rep", source="test_homography{peers}{tag}"),
         *_speed_cols("speed", "640x480 ms p50 / p90 idle", "x SIFT"),
         Col("p90 ms, one busy core", "640x480:extract:p90_ms", source="speed_load1")),
        note="Validation: `bench make-val` (200 pairs from 40 held-out photos). Test: `../shared/data/homography` "
             "(22 real pairs). 2048 keypoints, NMS 5 (ours), mutual-NN matching, RANSAC 3 px. Speed: the same 8-bit "
             "640x480 image through each method's public path, 2 threads on a 2-core CPU; \"-\": not measured "
             "(the bf16 and untrained rows have the default's networks)."),
    "validation": Table(_rows("val_homography{peers}", _OURS_AND_PEERS + ((_COARSER_LABEL, "sobelnet-ms"),),
                              fast=True, budget="val_lite_msb"),
        _HOMOGRAPHY),
    "precision": Table((Row("**DesNet in float32** (default)", "val_homography", "sobelnet"),
                        Row("DesNet in bf16", "val_homography", "sobelnet-lite-bf16"),
                        Row("bf16 features of the first image against float32 ones of the second",
                            "val_homography", "sobelnet-bf16-vs-fp32")),
                       (Col("validation %M.S@5", "ms"), Col("validation %MMA@1 / @3 / @5", "mma1/mma3/mma5"),
                        Col("validation H@1 / @3 / @5", "h1/h3/h5"),
                        Col("test %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="test_homography")),
                       note="The default's networks in every row; 2048 keypoints, NMS 5, mutual NN, RANSAC 3 px. "
                            "Without native bf16 (this CPU) bf16 is emulated: the same numerics as on an AMX / "
                            "AVX512-BF16 CPU, not its speed. Where MMA is equal, H@t moves by a few pairs (RANSAC "
                            "on slightly different matches; one validation pair is 0.5 points, one test pair 4.5)."),
    "train_step": Table(_TRAIN_STEP_ROWS, (Col("data s", "data_s"), Col("forward + backward + Adam s", "step_s"),
                                          Col("s / step", "total_s")), precision_col=False,
                        note="Batch 4, crops 240x320 of the shipped sample photos, 2 threads, the stages' default "
                             "configs, median of 20 steps outside a Trainer. The 0.4.0 rows: the same command with "
                             "0.4.0's `losses.py` and `data/sampling.py` in place."),
    "equal_count": Table(tuple(Row(label, f"val_equal_count{tag}", m, tag=tag) for label, m, tag in (
        (f"**default** (`image_scales={_DEFAULT_SCALES}`), 2048 keypoints", "sobelnet", ""),
        ("default at RootSIFT's count on each image", "sobelnet@sift-count", ""),
        ("`image_scales=(1.0,)` (the default to 0.6.3), 2048 keypoints", "sobelnet-one-scale", ""),
        ("`image_scales=(1.0,)` at RootSIFT's count on each image", "sobelnet-one-scale@sift-count", ""),
        ("`image_scales=(1.0, 0.7071)`, `describe_scale=0.7071`, 2048 keypoints", "sobelnet-ms-coarse-desc",
         "_coarse_desc"),
        ("`image_scales=(1.0, 0.7071)`, `describe_scale=0.7071` at RootSIFT's count on each image",
         "sobelnet-ms-coarse-desc@sift-count", "_coarse_desc"),
        ("`image_scales=(1.0, 0.7071)`, 2048 keypoints", "sobelnet-ms", ""),
        ("`image_scales=(1.0, 0.7071)` at RootSIFT's count on each image", "sobelnet-ms@sift-count", ""),
        ("OpenCV RootSIFT", "sift", ""))),
        (Col("validation %Rep@3", "rep"), Col("validation %MMA@1 / @3", "mma1/mma3"),
         Col("validation H@1 / @3", "h1/h3"),
         Col("validation kpts", "kpts"),
         Col("test %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="test_equal_count{tag}"),
         Col("test kpts", "kpts", source="test_equal_count{tag}")),
        note="`bench homography --equal-count sift`: ours again with, on each image, only the best-scoring keypoints "
             "up to the number RootSIFT returned there (kpts: the shared-view count, as in every table). NMS 5 "
             "(ours), mutual NN, RANSAC 3 px."),
    "keypoint_teachers": Table((
        Row("0.4.0's `fast` SobelNet (4 channels, distilled from the `paper` SobelNet)", "val_sobelnet_040",
            "sobelnet"),
        Row("4 channels, shipped warm start + ALIKED-n16's score map, step 100", "val_kp_aliked_n16_100", "sobelnet"),
        Row("4 channels, shipped warm start + ALIKED-n16's score map, step 200", "val_kp_aliked_n16_200", "sobelnet"),
        Row("8 channels, from scratch, `paper` SobelNet teacher, step 300 (best val/rep of 500)",
            "val_fast8_paper_300", "sobelnet"),
        Row("8 channels, from scratch, ALIKED-t16's score map, step 200", "val_fast8_aliked_t16_200", "sobelnet"),
        Row("8 channels, from scratch, ALIKED-t16's score map, step 400", "val_fast8_aliked_t16_400", "sobelnet")),
        _CHECK_COLS, note="Validation benchmark, the shipped `fast` DesNet in every row, 2048 keypoints, NMS 5. "
                          "SobelNet MACs at 640x480: 4 channels 0.108 G, 8 channels 0.370 G (`paper` 1.889 G)."),
    "localisation": Table((
        Row("0.4.0's `fast` SobelNet (the warm start)", "val_sobelnet_040", "sobelnet"),
        Row("+ localisation term, weight 1, step 600", "val_loc1_600", "sobelnet"),
        Row("+ localisation term, weight 5, step 200", "val_loc5_200", "sobelnet"),
        Row("**+ localisation term, weight 5, step 600 (shipped in 0.5.0)**", "val_loc5_600", "sobelnet"),
        Row("+ localisation term, weight 5, step 900", "val_loc5_900", "sobelnet"),
        Row("+ localisation term, weight 5, step 1200", "val_loc5_1200", "sobelnet")),
        _CHECK_COLS, note="Validation benchmark, the shipped `fast` DesNet in every row, 2048 keypoints, NMS 5. The "
                          "same network (0.108 GMACs), so the same speed. Chosen: the highest mean of MMA@1, MMA@3 "
                          "and H@3."),
    "lite_detector": Table((
        Row("0.5.0's `fast` SobelNet (4 channels, full resolution)", "val_loc5_600", "sobelnet"),
        Row("`lite`, with biases, from scratch, `paper` SobelNet teacher, step 500", "val_lite_s2d2_biased_500",
            "sobelnet"),
        Row("`lite` without biases, from scratch, `paper` SobelNet teacher, step 500", "val_lite_s2d2_500", "sobelnet"),
        Row("one level (`scales=(1.0,)`), with biases, step 500", "val_lite_s2d1_biased_500", "sobelnet"),
        Row("one level (`scales=(1.0,)`), step 600", "val_lite_s2d1_600", "sobelnet"),
        Row("`lite` + 0.5.0's `fast` SobelNet as the teacher, step 300", "val_lite_s2d2_tfast_300", "sobelnet"),
        Row("`lite` + 0.5.0's `fast` SobelNet as the teacher, step 600", "val_lite_s2d2_tfast_600", "sobelnet"),
        Row("**`lite` + 0.5.0's `fast` SobelNet as the teacher, step 900 (shipped)**", "val_lite_s2d2_tfast_900",
            "sobelnet")),
        _CHECK_COLS, note="Validation benchmark, the 0.5.0 `fast` DesNet in every row, 2048 keypoints, NMS 5. "
                          "SobelNet GMACs at 640x480: `fast` 0.108, `lite` 0.138, one level 0.088. Chosen: the "
                          "highest mean of MMA@1, MMA@3 and H@3."),
    "lite_finetune": Table(_lite_finetune_rows, _SNAPSHOT_COLS,
                           note=f"{_AT_DEFAULT_0_6_6}, the shipped `lite` SobelNet of 0.6.0-0.6.6 in every snapshot "
                                f"row. {_BASELINES_NOTE} Chosen: the highest mean of MMA@1, MMA@3 and H@3."),
    "lite_finetune_paired": Table(_paired_rows("paired_lite_ft", "the start"), _PAIRED_COLS, precision_col=False,
                                  note=f"{_PAIRED_NOTE}: a range that excludes 0 is a difference the validation set "
                                       "can see."),
    "lite_finetune_control": Table(_paired_rows("paired_lite_ft_control", "the control's step +4000"), _PAIRED_COLS,
                                   precision_col=False,
                                   note="`ftC`'s snapshots minus the control run's best snapshot (`ftB` step +4000, "
                                        "the highest mean of its four), pair by pair, as above."),
    "levers": Table((
        Row("0.4.0's `fast` SobelNet: the start of the detector rows", "val_sobelnet_040", "sobelnet"),
        Row("a detector that localises: + the localisation term (0.5.0, shipped)", "val_loc5_600", "sobelnet"),
        Row("a detector that localises: 8 channels, ALIKED-t16's keypoint map as the teacher (0.5.0, dropped)",
            "val_fast8_aliked_t16_400", "sobelnet"),
        Row("a detector that localises: ALIKED-n16's keypoint map as the teacher (0.5.0, dropped)",
            "val_kp_aliked_n16_200", "sobelnet"),
        Row("`lite` DesNet, step 3000: the start of the descriptor rows", "val_lite_ds2_3000", "sobelnet"),
        Row("a descriptor teacher that is a descriptor: ALIKED-n16's SDDH descriptors, +100 (0.6.1, dropped)",
            "val_lite_sddh_100", "sobelnet"),
        Row("a wider DesNet at lower resolution: 128 channels at 1/16, step 1250 (0.6.1, dropped)",
            "val_lite_w16_1250", "sobelnet"),
        Row("a longer schedule: the `lite` DesNet at step 4500 (0.6.1, shipped to 0.6.5)", "val_lite_ds2_4500",
            "sobelnet"),
        Row("0.6.5's networks at one scale: the start of the multi-scale rows", "val_homography_065",
            "sobelnet-one-scale"),
        Row("a second scale that costs little: `image_scales=(0.75, 0.5)` (0.6.4, shipped)", "val_homography_065",
            "sobelnet"),
        Row("the DesNet trained across the two levels (0.6.6, shipped)", "val_homography_066", "sobelnet"),
        Row("the `lite` SobelNet's localisation fine-tune (0.6.7, shipped), at the rows' score_ratio 0.01",
            "val_sr067_0.01", "sobelnet"),
        Row("the same at its re-checked score_ratio 0.005 (0.6.7, shipped)", "val_homography_067", "sobelnet"),
        Row(f"the scale sets re-checked with these networks, `image_scales={_DEFAULT_SCALES}` (0.6.8, shipped)",
            "val_homography_068", "sobelnet"),
        Row("the DesNet's cross-level loss at 0.6.8's level ratio, step +3000 (0.6.9, dropped)", "val_lite_ftD_3000",
            "sobelnet"),
        Row("harder negatives: the DesNet's points 3 px apart, step +3000 (0.6.10, dropped)", "val_lite_ftJ_3000",
            "sobelnet"),
        Row("the DesNet's circle loss at `gamma = 16`, step +6000 (0.6.10, shipped)", "val_homography_0610",
            "sobelnet"),
        Row("a cosine-annealed learning rate from 0.6.10's DesNet, step +6000 (0.6.11, dropped)", "val_long_ftL_6000",
            "sobelnet"),
        Row("the same run resumed, step +12000 (0.6.11, shipped)", "val_homography_0611", "sobelnet"),
        Row("the `lite` SobelNet's localisation fine-tune again, its own teacher, step +1500 (0.6.12, shipped)",
            "val_homography_0612", "sobelnet"),
        Row("the localisation fine-tune run twice more from 0.6.12's file, `locF` step +1500 (0.6.13, dropped)",
            "val_lite_locF_1500", "sobelnet"),
        Row("found at `(1.0, 0.7071)`, described at 0.7071 of it (`describe_scale=0.7071`, 0.6.13, an option: "
            "over the default's time)", "val_coarse_desc", "sobelnet-ms-coarse-desc"),
        Row("a cheaper DesNet: 0.6.11's with layers 4 and 6 factored, step +6750 (0.6.14, dropped: over the budget)",
            "val_desnet_f46_6750", "sobelnet"),
        Row("a cheaper DesNet: layer 4 factored, step +6000 (0.6.14, dropped: over the budget)", "val_desnet_f4_6000",
            "sobelnet"),
        Row("**the default** (0.6.15): the layers 4 and 6 factored DesNet of 0.6.14 (step +6750), the one network "
            "within the budget once extraction made fewer passes (shipped)", "val_homography", "sobelnet"),
        Row("OpenCV RootSIFT", "val_homography_peers", "sift", peer=True),
        Row("ALIKED-t16", "val_homography_peers", "aliked-t16", peer=True)),
        (Col("%Rep@3", "rep"), Col("%Loc@1", "loc1"), Col("%MMA@1 / @3", "mma1/mma3"), Col("H@3", "h3"),
         Col("kpts", "kpts")),
        note="Validation benchmark, 2048 keypoints, NMS 5, mutual NN. Each group of rows against its own start in "
             "the same protocol: the detector rows with the `fast` DesNet at one scale, the descriptor rows with "
             "the `lite` SobelNet at one scale (both at the `score_ratio` of their time, 0.001), the last rows at "
             "the scales of 0.6.4-0.6.7, `(0.75, 0.5)`, and score_ratio 0.01, then 0.6.7's threshold, then the "
             "default's scales of 0.6.8 (the rows after it too); the source lines name each file's threshold and "
             "scales."),
    "lite_localisation": Table(_lite_localisation_rows, _SNAPSHOT_COLS,
                               note=f"{_AT_DEFAULT_0_6_6}, the 0.6.6 `desnet_lite.pth` in every snapshot row. "
                                    f"{_BASELINES_NOTE} Chosen by the rule written before the runs "
                                    "(docs/training.md)."),
    "lite_localisation_paired": Table(_paired_rows("paired_lite_loc", "the start", _LOC_RUNS), _PAIRED_COLS,
                                      precision_col=False, note=f"{_PAIRED_NOTE}."),
    "lite_localisation_0612": Table(_lite_localisation_0612_rows, _SNAPSHOT_COLS,
                                    note=_at_default_0_6_8("the rule", "0.6.11's `desnet_lite.pth`",
                                                           "docs/results/shipped.json")),
    "lite_localisation_0612_paired": Table(_paired_rows("paired_lite_loc_0612", "0.6.11's default", _LOC0612_RUNS),
                                           _PAIRED_COLS, precision_col=False, note=f"{_PAIRED_NOTE}."),
    "lite_localisation_0613": Table(_lite_localisation_0613_rows, _SNAPSHOT_COLS,
                                    note=_at_default_0_6_8("the rule", "0.6.11's `desnet_lite.pth`",
                                                           "docs/results/shipped.json")),
    "lite_localisation_0613_paired": Table(_paired_rows("paired_lite_loc_0613", "0.6.12's default", _LOC0613_RUNS,
                                                        _LOC0613_OFFSETS),
                                           _PAIRED_COLS, precision_col=False, note=f"{_PAIRED_NOTE}."),
    "desnet_factored_0614": Table(_desnet_factored_0614_rows, _SNAPSHOT_COLS,
                                  note=_at_default_0_6_8("the rule", "0.6.12's `sobelnet_lite.pth`",
                                                         "docs/results/shipped.json")),
    "desnet_factored_0614_paired": Table(_paired_rows("paired_desnet_factored_0614", "0.6.12's default",
                                                      _FACTORED0614_RUNS),
                                         _PAIRED_COLS, precision_col=False, note=f"{_PAIRED_NOTE}."),
    "desnet_factored_0614_speed": Table(
        _factored_0614_speed_rows, _SCALE_SET_COLS,
        note="Validation benchmark (2048 keypoints, NMS 5, mutual NN, RANSAC 3 px), 0.6.12's SobelNet in every row of "
             "ours; `bench speed --methods sobelnet,sift --repeats 30` (2 threads, idle, the thread policy; "
             "`--weights` of the snapshot for a run's row), two runs per network (a: the default, f46, f4 in turn; "
             "then b), each with SIFT in the same run. The rule (docs/results/shipped.json): among the rows whose "
             "p50 and p90 are at most 0.5x SIFT's at both sizes in both runs, the highest mean of MMA@1, MMA@3 and "
             "H@3 ships (a run's row also needs a paired mean of the three at least -1.0 against the default); "
             "none: the default stays."),
    "desnet_factored_0615_speed": Table(
        _factored_0615_speed_rows, _SCALE_SET_COLS,
        note="The validation columns are the networks' 0.6.14 results (table desnet_factored_0614: the same networks, "
             "the same features to float rounding); `bench speed --methods sobelnet,sift --repeats 30` of 0.6.15's "
             "extraction (run by the commit before the version number moved to 0.6.15, so their source lines say "
             "0.6.14; 2 "
             "threads, idle, the thread policy; `--weights` of the snapshot), two runs per network (a: the default, "
             "f4, f46 in turn; then b), each with SIFT in the same run. The rule (docs/results/shipped.json, "
             "`desnet_lite_factored_0615`, 0.6.14's): among the rows whose p50 and p90 are at most 0.5x SIFT's at "
             "both sizes in both runs, the highest mean of MMA@1, MMA@3 and H@3 ships; none: the default stays."),
    "desnet_f46_resumed_0615": Table(
        (Row("**0.6.15's default**: `f46` step +6750 (the run stopped by 0.6.14's deadline)", "val_homography",
             "sobelnet"),
         Row(f"{_F46_RESUMED['f46']}, step +8000", "val_desnet_f46_8000", "sobelnet")), _SNAPSHOT_COLS,
        note="Validation benchmark at the default's settings ((0.84, 0.5), 2048 keypoints, NMS 5, score_ratio 0.005, "
             "mutual NN), 0.6.12's SobelNet in both rows."),
    "desnet_f46_resumed_0615_paired": Table(_paired_rows("paired_desnet_f46_resumed_0615", "0.6.15's default",
                                                         _F46_RESUMED), _PAIRED_COLS, precision_col=False,
                                            note=f"{_PAIRED_NOTE}. The rule (docs/results/shipped.json, "
                                                 "`desnet_lite_f46_resumed_0615`): the snapshot replaces the default's "
                                                 "DesNet if the range of the mean of the three is above 0."),
    "lite_finetune_068": Table(_lite_finetune_068_rows, _SNAPSHOT_COLS, note=_at_default_0_6_8("the rule")),
    "lite_finetune_068_paired": Table(_paired_rows("paired_lite_ft_068", "0.6.8's default", _FT068_RUNS),
                                      _PAIRED_COLS, precision_col=False, note=f"{_PAIRED_NOTE}."),
    "lite_finetune_0610": Table(_lite_finetune_0610_rows, _SNAPSHOT_COLS, note=_at_default_0_6_8("the rules")),
    "lite_finetune_0610_paired": Table(_paired_rows("paired_lite_ft_0610", "0.6.8's default", _FT0610_RUNS),
                                       _PAIRED_COLS, precision_col=False, note=f"{_PAIRED_NOTE}."),
    "lite_long_0611": Table(_lite_long_0611_rows, _SNAPSHOT_COLS,
                            note=_at_default_0_6_8("the rule") + " `ftH`'s steps count from 0.6.6's DesNet (its "
                                 "start), `ftL`'s from 0.6.10's."),
    "lite_long_0611_paired": Table(_paired_rows("paired_lite_long_0611", "0.6.10's default", _FT0611_RUNS),
                                   _PAIRED_COLS, precision_col=False, note=f"{_PAIRED_NOTE}."),
    "lite_long_0611_continuation": Table(_lite_long_0611_continuation_rows, _SNAPSHOT_COLS,
                                         note=_at_default_0_6_8("the rule and its amendment",
                                                                where="docs/results/shipped.json")
                                         + " Steps count on from 0.6.11's DesNet (`ftH` step 12000)."),
    "lite_long_0611_continuation_paired": Table(
        _paired_rows("paired_lite_long_0611_continuation", "0.6.11's default", _FT0611_CONT_RUNS), _PAIRED_COLS,
        precision_col=False,
        note="Each snapshot's validation result minus 0.6.11's default (`ftH` step 12000), pair by pair, as above."),
    "multiview_paired": Table(_paired_rows("paired_multiview", "0.6.5's DesNet"), _MULTIVIEW_PAIRED_COLS,
                              precision_col=False,
        note="0.6.6's default (its DesNet, 0.6.0-0.6.6's SobelNet) minus the same run with the `desnet_lite.pth` of "
             "0.6.1-0.6.5, the pose AUCs recomputed on each of 2000 resamplings of the 44 pairs (`bench paired`)."),
    "multiview_paired_sobelnet": Table(_paired_rows("paired_multiview_sobelnet", "0.6.6's SobelNet", _LOC_RUNS),
                                       _MULTIVIEW_PAIRED_COLS, precision_col=False,
                                       note="0.6.7's default's multi-view result (`multiview_067`) minus 0.6.6's "
                                            "default (the same DesNet), as above."),
    "multiview_paired_desnet_0610": Table(_paired_rows("paired_multiview_0610", "0.6.8's default", _FT0610_RUNS),
                                          _MULTIVIEW_PAIRED_COLS, precision_col=False,
                                          note="0.6.10's default's multi-view result (`multiview_0610`) minus "
                                               "0.6.8's default (`multiview_068`: 0.6.6's DesNet, the same "
                                               "SobelNet), as above."),
    "multiview_paired_desnet_0611": Table(_paired_rows("paired_multiview_0611", "0.6.10's default", _FT0611_RUNS),
                                          _MULTIVIEW_PAIRED_COLS, precision_col=False,
                                          note="0.6.11's default's multi-view result (`multiview_0611`: its "
                                               "DesNet) minus 0.6.10's default (`multiview_0610`: the same "
                                               "SobelNet), as above."),
    "multiview_paired_sobelnet_0612": Table(
        _paired_rows("paired_multiview_0612", "0.6.11's default", _LOC0612_RUNS), _MULTIVIEW_PAIRED_COLS,
        precision_col=False,
        note="The 0.6.12 default's multi-view result (`multiview_0612`: 0.6.12's SobelNet) minus 0.6.11's default re-run "
             "(0.6.7's `sobelnet_lite.pth` through `--weights`, the same DesNet), as above."),
    "scale_mnn_validation": _scale_mnn_table("val_homography{peers}", "val_scale_mnn{peers}"),
    "scale_mnn_test": _scale_mnn_table("test_homography{peers}", "test_scale_mnn{peers}"),
    "zoom_validation": _zoom_table("val_homography{peers}"),
    "zoom_test": _zoom_table("test_homography{peers}"),
    "lite_descriptor": Table(_lite_descriptor_rows,
                             _CHECK_COLS + (Col("viewpoint MMA@1 / @3", "mma1/mma3", split="v"),),
                             note="Validation benchmark, the shipped `lite` SobelNet in every row, 2048 keypoints, "
                                  "NMS 5. DesNet GMACs at 640x480: `fast` 1.07, last layer 1x1 0.76, `lite` (first "
                                  "and last 3x3 layers factored) 0.61, four layers factored 0.31, stride 16 0.68. "
                                  "Chosen: the highest mean of MMA@1, MMA@3 and H@3."),
    "configurations": Table((
        Row(_DEFAULT_LABEL, "val_homography", "sobelnet"),
        Row(_ONE_SCALE_LABEL, "val_homography", "sobelnet-one-scale"),
        Row("`fast` (the 0.1-0.5 default)", "val_homography_fast", "sobelnet-fast"),
        Row("`paper` (Fig. 1, Fig. 2)", "val_homography_peers", "sobelnet-paper"),
        Row("`lite` SobelNet + `fast` DesNet", "val_lite_s2d2_tfast_900", "sobelnet", tag="_lite_fast_desnet"),
        Row("`lite` SobelNet + four factored DesNet layers (500 steps)", "val_lite_ds4_500", "sobelnet",
            tag="_lite_ds4"),
        Row(_COARSER_LABEL, "val_homography", "sobelnet-ms"),
        Row("`lite`, `image_scales=(1.0, 0.5)`", "val_lite_ms05", "sobelnet", tag="_scales_1_0.5_a"),
        Row(_BUDGET_LABEL, "val_lite_msb", "sobelnet-ms-budget",
            tag="_scales_0.7071_0.5_a", tag_method="sobelnet"),
        Row("OpenCV RootSIFT", "val_homography_peers", "sift")),
        (Col("%Loc@1", "loc1"), Col("%MMA@1 / @3", "mma1/mma3"), Col("H@3", "h3"),
         Col("viewpoint MMA@3", "mma3", split="v"),
         Col("SobelNet + DesNet GMACs", "640x480:SobelNet:gmacs/640x480:DesNet:gmacs", source="speed{tag}"),
         *_speed_cols("speed{tag}")),
        note="Validation benchmark (2048 keypoints, NMS 5, mutual NN, RANSAC 3 px) and `bench speed` (the same "
             "8-bit 640x480 image, 2 threads, idle; each speed run times OpenCV SIFT too, so x SIFT is within its "
             "run). The rows with their own speed run use `--weights` folders of the runs in docs/training.md, or "
             "`--image-scales`; the thread policy of `realtime=True` in every row. The two `--weights` rows ran "
             "in 0.6.1 at one scale and score_ratio 0.001 (their run folders were not kept). The default, "
             "one-scale and coarser-scale rows run 0.6.12's localisation fine-tuned SobelNet and 0.6.11's DesNet (the "
             "cross-level circle loss at `gamma = 16`, 12000 steps; the networks' architecture, so their time, is "
             "0.6.6's) at "
             "`lite`'s score_ratio of 0.6.7, 0.005; the other `lite` rows ran before them, "
             "at 0.01 (each source line names its score_ratio and the default's image_scales)."),
    "coarse_description": Table((
        Row(_DEFAULT_LABEL, "val_homography", "sobelnet", tag="_homography"),
        Row(_ONE_SCALE_LABEL, "val_homography", "sobelnet-one-scale", tag="_homography"),
        Row(_COARSE_DESC_LABEL, "val_coarse_desc", "sobelnet-ms-coarse-desc", tag="_coarse_desc"),
        Row(_COARSER_LABEL, "val_homography", "sobelnet-ms", tag="_homography"),
        Row("untrained (both networks random, seed 0)", "val_homography", "sobelnet-random", tag="_homography"),
        Row("`paper` configuration", "val_homography_peers", "sobelnet-paper", peer=True, tag="_homography"),
        Row("OpenCV RootSIFT", "val_homography_peers", "sift", peer=True, tag="_homography")),
        (Col("%Loc@1", "loc1"), Col("%MMA@1 / @3", "mma1/mma3"), Col("H@3", "h3"),
         Col("viewpoint MMA@1 / @3", "mma1/mma3", split="v"),
         Col("test %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="test{tag}{peers}"),
         Col("SobelNet + DesNet GMACs", "640x480:SobelNet:gmacs/640x480:DesNet:gmacs", source="speed_coarse_desc_a"),
         _speed_cols("speed_coarse_desc_a")[0], *_ratio_runs("speed_coarse_desc_a", "speed_coarse_desc_b")),
        note="Validation benchmark (2048 keypoints, NMS 5, mutual NN, RANSAC 3 px), the test pairs in the same "
             "protocol (reported, not used for any choice), and two `bench speed` runs of the five methods "
             "(interleaved rounds, 2 threads, idle, the thread policy, SIFT in each run). 0.6.12's networks in "
             "every trained row of ours; the untrained and `paper` rows were not in these speed runs (the "
             "untrained networks take the default's time; `paper`'s: \"Speed\")."),
    "scale_sets": _scale_set_table(
        _SCALE_SETS, "_scales_", "the `lite` networks of 0.6.1-0.6.5 in every row (the scale sets were chosen "
        "before the 0.6.6 DesNet), score_ratio 0.01; `bench speed --methods sobelnet,sift --image-scales S "
        "--repeats 90` (2 threads, idle, the thread policy, oneDNN's own primitive cache), two runs per set (a: "
        "every set in turn, then b), each with SIFT in the same run. Chosen:"),
    "scale_sets_068": _scale_set_table(
        _SCALE_SETS_068, "_scales068_", "0.6.7's networks (the localisation fine-tuned `lite` SobelNet, 0.6.6's "
        "cross-level DesNet) in every set's row at `lite`'s score_ratio of 0.6.7, 0.005; `bench speed` as above, two runs "
        "per set (a: every set in turn, then b). The baselines on the same validation protocol: the untrained "
        "networks at the default's scales, the `paper` configuration and RootSIFT (their times: \"Speed\" below). "
        "The rule, written before these runs (docs/results/shipped.json, `image_scales_068`), is 0.6.3's:",
        _baselines("val_homography_0612")),
    "scale_sets_0611": _scale_set_table(
        _SCALE_SETS_0611, "_scales068_", "0.6.7's SobelNet and 0.6.11's DesNet (`ftH` step 12000) in every set's row "
        "at score_ratio 0.005; the speed columns are 0.6.8's two runs of the same sets (the networks' architecture, "
        "so their time, has not changed since). The candidates are the six sets that held the budget in both of "
        "those runs. The baselines on the same validation protocol: the untrained networks at the default's scales, "
        "the `paper` configuration and RootSIFT. The rule, written before these runs (docs/results/shipped.json, "
        "`image_scales_0611`), is 0.6.3's:",
        _baselines("val_homography_0612")),
    "scale_sets_068_paired": Table(tuple(Row(f"`({a}, 0.5)` minus `(0.75, 0.5)`", "paired_scales_068", f"{a}_0.5")
                                         for a in ("0.84", "0.8")), _PAIRED_COLS, precision_col=False,
                                   note="The two sets of the table above that hold the budget with the means nearest "
                                        "to `(0.75, 0.5)`'s, pair by pair against its run (the same 200 validation pairs, 0.6.7's "
                                        "networks, score_ratio 0.005), and the 2.5-97.5 % range of the mean "
                                        "difference over 2000 resamplings of the pairs (`bench paired`)."),
    "scale_sizes": Table(tuple(Row(label, source, method, tag=f"scales_{tag}", tag_method="sobelnet")
                               for label, source, method, tag in _SCALE_SETS if tag in _SIZE_CHECKED) + tuple(
        Row(label, "val_homography_peers", m, tag="peers", tag_method=m) for label, m in (
            ("`paper` configuration (one scale)", "sobelnet-paper"), ("OpenCV RootSIFT", "sift"), ("XFeat", "xfeat"))),
        tuple(Col(f"{what} %Loc@1, %MMA@1 / @3, H@3", "loc1/mma1/mma3/h3", source=src) for what, src in (
            ("240 px, downscaled", "val_400_{tag}"), ("216-384 px, each photo's own pixels", "val_native_{tag}"),
            ("480 px, enlarged (the validation set)", None))) + (
            Col("kpts at 240 px", "kpts", source="val_400_{tag}"), Col("at own size", "kpts", source="val_native_{tag}"),
            Col("at 480 px", "kpts")),
        note="The same 40 held-out photos and drawn changes (`bench make-val ... --longest L`, seed 0): L = 400 "
             "(the reference window 240 px on its longest side, the photo downscaled with antialiasing), L = 0 "
             "(each photo at its own size, no resampling: 216-384 px windows) and the default L = 800 (every "
             "photo enlarged 1.25-1.67x: 480 px windows, softer than any photo). 2048 keypoints, NMS 5 (ours), "
             "mutual NN, RANSAC 3 px, score_ratio 0.01, the `lite` networks of 0.6.1-0.6.5; the three sets that hold "
             "the speed budget and `(1.0, 0.5)`."),
    "selection": Table(_snapshots, _SELECTION),
    "checks": Table((Row("NMS 3", "val_nms3", "sobelnet"), Row("NMS 5 (the default)", "val_sr0.001", "sobelnet"),
                     Row("NMS 9", "val_nms9", "sobelnet"), Row("NMS 15", "val_nms15", "sobelnet")), _CHECK_COLS,
                    note="score_ratio 0.001 (the default of 0.6.2, when these ran) in every row; 2048 keypoints."),
    "checks_scales": Table((Row("NMS 3", "val_ms_nms3", "sobelnet"),
                            Row("**NMS 5 (the default)**", "val_homography_065", "sobelnet"),
                            Row("NMS 9", "val_ms_nms9", "sobelnet")), _CHECK_COLS,
                           note="The default of 0.6.4 (`image_scales=(0.75, 0.5)`, score_ratio 0.01) in every row, with "
                                "the `lite` DesNet of 0.6.1-0.6.5; 2048 keypoints, mutual NN, RANSAC 3 px."),
    "score_ratio": Table((*(Row(f"**score_ratio {r:g} (chosen in 0.6.3)**" if r == 0.01 else f"score_ratio {r:g}"
                                + (" (the default before 0.6.3)" if r == 0.001 else ""), f"val_sr{r:g}", "sobelnet")
                            for r in _SCORE_RATIOS),
                          Row("OpenCV RootSIFT", "val_homography_peers", "sift")), _CHECK_COLS,
                         note="Validation benchmark, the shipped networks, NMS 5, 2048 keypoints, mutual NN. "
                              "Chosen by the rule stated before these runs: the highest mean of MMA@1, MMA@3 and "
                              "H@3 among the ratios that keep at least 75 % of 0.001's keypoints (1152 of 1536)."),
    "score_ratio_scales": Table((*(Row(f"score_ratio {r:g}", f"val_ms_sr{r:g}", "sobelnet") for r in (0.001, 0.005)),
                                 Row("**score_ratio 0.01 (chosen in 0.6.4)**", "val_homography_065", "sobelnet"),
                                 Row("score_ratio 0.02", "val_ms_sr0.02", "sobelnet"),
                                 Row("OpenCV RootSIFT", "val_homography_peers", "sift")), _CHECK_COLS,
                                note="Validation benchmark, the networks of 0.6.4 (the `lite` DesNet of 0.6.1-0.6.5) at the "
                                     "default of 0.6.4, `image_scales=(0.75, 0.5)`, NMS 5, 2048 keypoints, mutual NN. The same "
                                     "rule as above: at least 75 % of 0.001's keypoints (1074 of 1432)."),
    "score_ratio_067": Table((*(Row(f"score_ratio {r:g}" + (" (the default of 0.6.3-0.6.6)" if r == 0.01 else ""),
                                     f"val_sr067_{r:g}", "sobelnet") if r != 0.005 else
                                 Row("**score_ratio 0.005 (chosen in 0.6.7)**", "val_sr067_0.005", "sobelnet")
                                 for r in (0.001, 0.005, 0.01, 0.02)),
                              Row("control: 0.6.6's SobelNet at score_ratio 0.005", "val_sobelnet066_sr0.005",
                                  "sobelnet"),
                              Row("OpenCV RootSIFT", "val_homography_peers", "sift")), _CHECK_COLS,
                             note="Validation benchmark, 0.6.7's SobelNet and 0.6.6's DesNet at the default of "
                                  "0.6.4-0.6.7, `image_scales=(0.75, 0.5)`, NMS 5, 2048 keypoints, mutual NN. The same rule as "
                                  "above: at least 75 % of 0.001's keypoints."),
    "score_ratio_068": Table((*(Row(f"score_ratio {r:g}", f"val_sr068_{r:g}", "sobelnet") if r != 0.005 else
                                 Row("**score_ratio 0.005 (the default since 0.6.7)**", "val_scales068_0.84_0.5",
                                     "sobelnet")
                                 for r in (0.001, 0.005, 0.01, 0.02)),
                              Row("OpenCV RootSIFT", "val_homography_peers", "sift")), _CHECK_COLS,
                             note="Validation benchmark, 0.6.7's networks at the default of 0.6.8, `image_scales=(0.84, "
                                  "0.5)`, NMS 5, 2048 keypoints, mutual NN. The same rule as above: at least 75 % of "
                                  "0.001's keypoints."),
    "rotation_scales": Table((Row("**rotation variant, `image_scales=(1.0,)` (its default)**", "rot_val", "sobelnet-rot"),
                              Row("rotation variant, `image_scales=(0.75, 0.5)`", "rot_val_scales_0.75_0.5",
                                  "sobelnet-rot")),
                             (Col("rotated %Rep@3", "rep"), Col("rotated %Ori@15", "ori15"),
                              Col("rotated %MMA@1 / @3 / H@3", "mma1/mma3/h3"), Col("rotated kpts", "kpts")),
                             note="The rotation family of the validation benchmark (40 held-out photos turned by "
                                  "45-315 degrees), 2048 keypoints, NMS 5, mutual NN, RANSAC 3 px."),
    "test": Table(_rows("test_homography{peers}", _OURS_AND_PEERS, fast=True, budget="test_homography_msb"),
                  _HOMOGRAPHY),
    "test_paper": Table(_rows("test_paper{peers}", _OURS_AND_PEERS), _CHECK_COLS),
    "multiview": Table(_rows("multiview{peers}", _OURS_AND_PEERS, budget="multiview_msb"), _MULTIVIEW),
    "rotation": Table(_rows("rot_val{peers}", _ROTATION_ROWS), _ROTATION_COLS,
                      note="Rotated: `bench make-val --families rotation` (200 pairs: 40 held-out photos, each turned "
                           "by 45-315 degrees). Upright val: the validation set above. Test: "
                           "`../shared/data/homography`. 2048 keypoints, NMS 5 (ours), mutual NN, RANSAC 3 px; speed "
                           "as in the speed table (2 threads, idle)."),
    "rotation_selection": Table(_rotation_snapshots, (
        Col("rotated %MMA@1 / @3 / H@3", "mma1/mma3/h3"), Col("rotated %M.S@5", "ms"),
        Col("upright val %MMA@1 / @3 / H@3", "mma1/mma3/h3", source="{up}"))),
    "throughput": Table(tuple(Row(label, "throughput", m) for label, m in _THROUGHPUT_ROWS),
                        (Col("images/s", "images_per_second"), Col("x own plain loop", "x_plain_loop"),
                         Col("time / SIFT plain loop", "time_vs_reference")), precision_col=False,
                        note="200 photos cut from the training photos to 640x480 JPEG; each row reads, decodes, "
                             "extracts and writes a fresh features.h5 (the file closed inside the time); 2048 "
                             "keypoints, NMS 5 (ours); torch and OpenCV on 2 threads of a 2-core CPU; median of 3 "
                             "alternating rounds."),
    "collection": Table((Row("first run, stopped by SIGTERM", "collection", "extract", split="stopped"),
                         Row("the same command again", "collection", "extract", split="resumed")),
                        (Col("exit", "returncode"), Col("written / skipped", "written/skipped"),
                         Col("complete / cut short in the file after", "complete_after/cut_short_after"),
                         Col("images/s", "images_per_second"),
                         Col("extracting process MB at 10 / 50 / 90 % (max)",
                             "rss_main_10/rss_main_50/rss_main_90/rss_main_max"),
                         Col("writer process MB at 10 / 50 / 90 %", "rss_writer_10/rss_writer_50/rss_writer_90")),
                        precision_col=False,
                        note="`kornia-sobelnet extract ../shared/data/train --format h5` (1 952 photos of 9 "
                             "collections, 321-640 px high and 333-640 px wide) with 0.5.0's default networks "
                             "(`fast`), 2048 keypoints, NMS 5, the default `--workers 1`; resident memory read from "
                             "/proc every 0.5 s."),
    "speed": Table(_rows("speed", _SPEED_ROWS), _SPEED, precision_col=True),
    "speed_budget": _speed_budget_table("speed_budget", _BUDGET_NOTE),
    "speed_budget_0613": _speed_budget_table("speed_budget_0613", f"{_BUDGET_NOTE} The same command again with 0.6.13 "
                                             "(0.6.12's networks: the architecture of 0.6.6)."),
    "pyramid_0614": _old_new_speed_table(
        "speed_pyr0614", "0.6.13's 1/2 level (the 5x5 blur of the image, then the resize)",
        "the 1/2 level at its own pixels (`ops._half_level`)",
        "The default (0.6.12's networks) in four `bench speed --methods sobelnet,sift --repeats 30` runs (2 threads, "
        "idle, the thread policy), in the order old a, new a, old b, new b: the old rows from a checkout of the commit "
        "before the change, each with SIFT in the same run."),
    "pipeline_0615": Table(
        (Row("0.6.12's networks, the extraction before 0.6.15 (0.6.12's run)", "val_homography_0612", "sobelnet"),
         Row("0.6.12's networks, the extraction of 0.6.15 (fewer passes)", "val_default_0611_0615", "sobelnet"),
         Row("0.6.15's default (`f46` step 6750), the extraction before 0.6.15 (0.6.14's run)", "val_desnet_f46_6750",
             "sobelnet"),
         Row("**0.6.15's default**, the extraction of 0.6.15", "val_homography", "sobelnet")), _SNAPSHOT_COLS,
        note="Validation benchmark at the default's settings ((0.84, 0.5), 2048 keypoints, NMS 5, score_ratio 0.005, "
             "mutual NN): each network pair with the extraction before and after 0.6.15's (detection on SobelNet's "
             "logits, the softplus at the maxima only; the 7-pass NMS; the cells of the lite SobelNet and the "
             "8-bit grey in fewer copies), the rows before it as their versions measured them (the 0.6.14 runs "
             "say 0.6.13 in their source lines: the version number had not moved yet)."),
    "pipeline_0615_speed": _old_new_speed_table(
        "speed_pipe0615", "the extraction of 0.6.14", "the extraction of 0.6.15 (fewer passes)",
        "0.6.12's networks (0.6.14's default) in four `bench speed --methods sobelnet,sift --repeats 30` runs (2 "
        "threads, idle, the thread policy), in the order old a, new a, old b, new b: the old rows from a checkout of "
        "0.6.14, the new ones with `--weights` of 0.6.12's two files, each with SIFT in the same run."),
    "speed_load": Table(_rows("speed_load1", tuple(r for r in _SPEED_ROWS if r[1] != "sobelnet-fast") + _CONTROL_ROWS),
                        _SPEED, precision_col=True,
                        note="One busy background process (`--load 1`)."),
}
