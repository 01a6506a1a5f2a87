"""Page layout of the report: A4 pages, titles, tables that fit, and a checker of the layout.

Every page is an A4 figure with a bold title (the section it belongs to) and an optional grey
subtitle; content starts below :data:`CONTENT_TOP`.  :func:`table` sizes its columns from
their text and shrinks the font until the table fits its axes' width; it draws a
:class:`CellTable` (matplotlib's table layout, a few artists instead of a patch and a text per
cell).  :func:`layout_problems`
reports every text that falls outside the page margins (:data:`MARGIN_MM`) or overflows its
table cell — the report's layout test runs it on every page.
"""

from __future__ import annotations

import functools
import textwrap

import matplotlib
from matplotlib import cbook
from matplotlib.artist import Artist

A4 = (8.27, 11.69)  # [in]
#: no ink within this distance of the paper's edge [mm]
MARGIN_MM = 5.0
#: the top of the content (figure coordinates): below the title, a two-line subtitle and a table's title
CONTENT_TOP = 0.885
#: the page footer's height (figure coordinates): content stays above it
FOOTER_TOP = 0.045


def wrap(text: str, width: int = 105) -> str:
    """Each line of ``text`` filled to ``width`` characters."""
    return "\n".join(textwrap.fill(line, width) for line in text.split("\n"))


def page(plt, title: str, subtitle: str = ""):
    """A new A4 figure with a bold title and an optional grey subtitle (at most two lines: the font
    shrinks for a longer one, so it never reaches the content below :data:`CONTENT_TOP`)."""
    fig = plt.figure(figsize=A4)
    fig.text(0.07, 0.965, title, fontsize=15 if len(title) <= 70 else 12, weight="bold", va="top")
    if subtitle:
        size, width = 8.5, 100
        while len(textwrap.wrap(subtitle, width)) > 2 and size > 6:
            size -= 0.5
            width = int(100 * 8.5 / size)
        fig.text(0.07, 0.94, wrap(subtitle, width), fontsize=size, va="top", color="0.3")
    return fig


def footer(fig, text: str) -> None:
    """The page's footer line (vehicle, page number), inside the margins."""
    fig.text(0.5, 0.022, text, ha="center", va="bottom", fontsize=8, color="0.3")


#: matplotlib's inset of a table placed at "upper left" (``Table.AXESPAD``), as a share of the axes
_AXES_PAD = 0.02
#: a row's height at ``row_scale`` 1 [pt]: matplotlib's table row (1.2 × its 10-pt ``Table.FONTSIZE``)
_ROW_PT = 12.0
#: the smallest font :func:`table` shrinks to [pt], and its step [pt]
_MIN_FONT, _FONT_STEP = 5.0, 0.5
#: a cell's text fits when it is this much narrower than the cell [px at the figure's dpi]
_FIT_SLACK_PX = 1.0


def _column_widths(rows: list[list[str]], header: list[str]) -> list[float]:
    cols = len(header)
    lengths = [max([len(str(header[j]))] + [len(str(r[j])) for r in rows]) + 2 for j in range(cols)]
    total = float(sum(lengths)) / (1.0 - 2 * _AXES_PAD)  # the table sits _AXES_PAD in from the axes' left edge
    return [n / total for n in lengths]


class TableCell:
    """One cell of a :class:`CellTable`: its box in the axes' coordinates and its text."""

    def __init__(self, table: "CellTable", box: tuple[float, float, float, float], text):
        self._table, self.box, self._text = table, box, text

    def get_text(self):
        """The cell's ``matplotlib.text.Text``."""
        return self._text

    def get_window_extent(self, renderer=None):
        """The cell's box in display coordinates."""
        from matplotlib.transforms import Bbox

        x0, y0, w, h = self.box
        return Bbox.from_bounds(x0, y0, w, h).transformed(self._table.axes.transAxes)


class CellTable(Artist):
    """A table drawn with a handful of artists: the header's shade, one path for every cell border
    (0.3 pt), and one centred text per cell.  ``get_celld()`` maps (row, column) — row 0 the header —
    to its :class:`TableCell`; ``get_window_extent()`` is the cells' union."""

    def __init__(self, ax, texts: list[list[str]], widths: list[float], row_height: float, fontsize: float):
        from matplotlib.patches import PathPatch, Rectangle
        from matplotlib.path import Path
        from matplotlib.text import Text

        super().__init__()
        #: the font size asked for [pt] (:func:`table` may shrink it to fit: :meth:`get_fontsize`)
        self.requested_fontsize = fontsize
        self.axes = ax
        self.set_figure(ax.figure)
        self.set_transform(ax.transAxes)
        self.set_clip_on(False)
        lefts = [_AXES_PAD + sum(widths[:j]) for j in range(len(widths) + 1)]
        top, n = 1.0 - _AXES_PAD, len(texts)
        tops = [top - i * row_height for i in range(n + 1)]
        self._cells: dict[tuple[int, int], TableCell] = {}
        for i, row in enumerate(texts):
            for j, s in enumerate(row):
                box = (lefts[j], tops[i + 1], widths[j], row_height)
                t = Text(lefts[j] + widths[j] / 2, tops[i + 1] + row_height / 2, s, ha="center", va="center",
                         fontsize=fontsize, clip_on=False)
                self._cells[i, j] = TableCell(self, box, t)
        shade = Rectangle((lefts[0], tops[1]), lefts[-1] - lefts[0], row_height, facecolor="0.9", linewidth=0,
                          edgecolor="none")
        verts = [(lefts[0], tops[-1]), (lefts[-1], tops[-1]), (lefts[-1], top), (lefts[0], top), (0, 0)]
        codes = [Path.MOVETO, Path.LINETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY]
        for y in tops[1:-1]:
            verts += [(lefts[0], y), (lefts[-1], y)]
            codes += [Path.MOVETO, Path.LINETO]
        for x in lefts[1:-1]:
            verts += [(x, tops[-1]), (x, top)]
            codes += [Path.MOVETO, Path.LINETO]
        grid = PathPatch(Path(verts, codes), fill=False, edgecolor="k", linewidth=0.3)
        self._artists = [shade, grid] + [c.get_text() for c in self._cells.values()]
        for a in self._artists:
            a.set_figure(ax.figure)
            a.set_transform(ax.transAxes)
            a.set_clip_on(False)

    def get_celld(self) -> dict[tuple[int, int], TableCell]:
        return self._cells

    def get_children(self):
        return list(self._artists)

    def get_fontsize(self) -> float:
        """The cells' font size [pt]."""
        return next(iter(self._cells.values())).get_text().get_fontsize()

    def set_fontsize(self, size: float) -> None:
        for c in self._cells.values():
            c.get_text().set_fontsize(size)
        self.stale = True

    def get_window_extent(self, renderer=None):
        from matplotlib.transforms import Bbox

        return Bbox.union([c.get_window_extent() for c in (self._cells[min(self._cells)],
                                                              self._cells[max(self._cells)])])

    def draw(self, renderer):
        if not self.get_visible():
            return
        renderer.open_group("table", gid=self.get_gid())
        for a in self._artists:
            a.draw(renderer)
        renderer.close_group("table")
        self.stale = False


@functools.lru_cache(maxsize=4)
def _measuring_renderer(dpi: float):
    """An Agg renderer of one pixel at ``dpi``: what a figure's canvas measures text with, without its page buffer."""
    from matplotlib.backends.backend_agg import RendererAgg

    return RendererAgg(1, 1, dpi)


@functools.lru_cache(maxsize=16384)
def _text_width(text: str, prop, dpi: float, hinting: tuple) -> float:
    """The width of ``text`` in the font ``prop`` (not to be changed after) at ``dpi`` [px]: as the figure's
    Agg canvas measures it for ``Text.get_window_extent`` (its widest line), without laying a Text out.
    ``hinting``: the rc settings the measurement depends on (a key of the cache)."""
    renderer = _measuring_renderer(dpi)
    return max(renderer.get_text_width_height_descent(line, prop, cbook.is_math_text(line))[0] if line else 0.0
               for line in text.split("\n"))


def _fit(texts: list[str], limits: list[float], fontsize: float, prop, dpi: float) -> float:
    """The font size of the shrink loop: ``fontsize``, else the first of the 0.5-pt steps down at which every
    text is at most its limit [px] wide, else the first step at or below 5 pt.

    Every text is measured once at ``fontsize``.  Widths scale with the size only roughly (hinting snaps the
    glyphs to pixels: up to ~10% narrower or wider at some sizes), so each smaller size is checked, but
    its texts in the order of their predicted overflow: a size too large is refused at its first text (one
    measurement), and only the size chosen measures them all (the one final check)."""
    steps = [fontsize]
    while steps[-1] > _MIN_FONT:
        steps.append(steps[-1] - _FONT_STEP)
    hinting = tuple(matplotlib.rcParams[k] for k in ("text.hinting", "text.hinting_factor", "text.kerning_factor"))
    props = {}

    def width(i: int, size: float) -> float:
        if size not in props:
            props[size] = prop.copy()
            props[size].set_size(size)
        return _text_width(texts[i], props[size], dpi, hinting)

    base = [width(i, fontsize) for i in range(len(texts))]
    if all(w <= lim for w, lim in zip(base, limits)):
        return fontsize
    for size in steps[1:-1]:
        order = sorted(range(len(texts)), key=lambda i: limits[i] - base[i] * size / fontsize)
        if all(width(i, size) <= limits[i] for i in order):
            return size
    return steps[-1]


def table(ax, rows: list[list[str]], header: list[str], fontsize: float = 8, col_widths=None, title: str = "",
          row_scale: float = 1.25) -> CellTable:
    """A table filling the width of ``ax`` (axes hidden), header row shaded; column widths from the text
    unless given, and the font shrunk in 0.5-pt steps (down to 5 pt) until every cell's text fits.
    Laid out as matplotlib's ``ax.table(loc="upper left")`` would (rows ``row_scale`` × 12 pt), drawn as a
    :class:`CellTable`."""
    ax.axis("off")
    ax.xaxis.set_visible(False)  # nor are its ticks computed (the title's placement asks for them)
    ax.yaxis.set_visible(False)
    if title:
        ax.set_title(title, fontsize=9.5, loc="left", weight="bold")
    widths = _column_widths(rows, header) if col_widths is None else \
        [w / sum(col_widths) * (1 - 2 * _AXES_PAD) for w in col_widths]
    fig = ax.figure
    height = _ROW_PT / 72.0 * fig.dpi / ax.bbox.height * row_scale
    texts = [list(map(str, header))] + [list(map(str, r)) for r in (rows or [["–"] * len(header)])]
    t = CellTable(ax, texts, widths, height, fontsize)
    measured = _measured(t)
    if measured:
        cells = [c for _key, c, _limit in measured]
        prop = cells[0].get_text().get_fontproperties()
        t.set_fontsize(_fit([c.get_text().get_text() for c in cells], [lim for *_, lim in measured], fontsize,
                            prop, fig.dpi))
    ax.add_artist(t)
    return t


def _measured(t: CellTable) -> list[tuple[tuple[int, int], TableCell, float]]:
    """(key, cell, the widest text it holds and still fits [px]) of each cell holding text."""
    return [(k, c, c.get_window_extent().width - _FIT_SLACK_PX) for k, c in t.get_celld().items()
            if c.get_text().get_text().strip()]


def _inside_other(ax, axes) -> bool:
    """A colour bar or secondary axis: drawn beside its parent axes, which it may touch."""
    return ax.get_label() == "<colorbar>" or any(ax in getattr(o, "child_axes", ()) for o in axes)


def layout_problems(fig, margin_mm: float = MARGIN_MM) -> list[str]:
    """What is wrong with a page's layout: each text outside the margins, each page-level text (title,
    subtitle, caption, footer) overlapping another or an axes' drawn area, each table cell whose text
    overflows it, each table running into the footer.  Empty when the page is clean."""
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    m = margin_mm / 25.4 * fig.dpi
    problems = []

    def outside(b) -> bool:
        return b.x0 < m or b.y0 < m or b.x1 > W - m or b.y1 > H - m

    for t in fig.texts:
        if t.get_visible() and t.get_text().strip() and outside(t.get_window_extent(renderer)):
            problems.append(f"text outside the margins: {t.get_text()[:40]!r}")
    for ax in fig.axes:  # what is drawn of each axes: ticks in view, labels, titles, legend, tables
        b = ax.get_tightbbox(renderer)
        if b is not None and outside(b):
            name = ax.get_title() or ax.get_ylabel() or ax.get_label() or "axes"
            problems.append(f"text outside the margins: axes {name[:40]!r} at ({b.x0 / W:.3f}, {b.y0 / H:.3f}, "
                            f"{b.x1 / W:.3f}, {b.y1 / H:.3f}) of the page")
    boxes = [(f"axes {ax.get_title() or ax.get_ylabel() or 'axes'!r}"[:50], ax.get_tightbbox(renderer))
             for ax in fig.axes if not _inside_other(ax, fig.axes)]
    texts = [(f"text {t.get_text()[:30]!r}", t.get_window_extent(renderer)) for t in fig.texts
             if t.get_visible() and t.get_text().strip()]
    for i, (name, b) in enumerate(texts):
        for other, ob in texts[i + 1:] + boxes:
            if ob is not None and b.overlaps(ob):
                problems.append(f"{name} overlaps {other}")
    for tab in fig.findobj(CellTable):
        for key, c, limit in _measured(tab):
            if c.get_text().get_window_extent(renderer).width > limit:
                problems.append(f"text overflows its table cell {key}: {c.get_text().get_text()[:40]!r}")
        if tab.get_window_extent(renderer).y0 < FOOTER_TOP * H - 1:
            problems.append("a table runs into the footer")
    return problems
