"""Page layout of the report: A4 pages, titles, tables that fit, and a checker of the layout.

Every page is an A4 figure with a bold title (the section it belongs to) and an optional grey
subtitle; content starts below :data:`CONTENT_TOP`.  :func:`table` sizes its columns from
their text and shrinks the font until the table fits its axes' width.  :func:`layout_problems`
reports every text that falls outside the page margins (:data:`MARGIN_MM`) or overflows its
table cell — the report's layout test runs it on every page.
"""

from __future__ import annotations

import textwrap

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


def _column_widths(rows: list[list[str]], header: list[str]) -> list[float]:
    cols = len(header)
    lengths = [max([len(str(header[j]))] + [len(str(r[j])) for r in rows]) + 2 for j in range(cols)]
    total = float(sum(lengths)) / (1.0 - 2 * _AXES_PAD)  # the table sits _AXES_PAD in from the axes' left edge
    return [n / total for n in lengths]


def table(ax, rows: list[list[str]], header: list[str], fontsize: float = 8, col_widths=None, title: str = "",
          row_scale: float = 1.25):
    """A table filling the width of ``ax`` (axes hidden), header row shaded; column widths from the text
    unless given, and the font shrunk (down to 5 pt) until every cell's text fits."""
    ax.axis("off")
    if title:
        ax.set_title(title, fontsize=9.5, loc="left", weight="bold")
    widths = _column_widths(rows, header) if col_widths is None else \
        [w / sum(col_widths) * (1 - 2 * _AXES_PAD) for w in col_widths]
    t = ax.table(cellText=rows or [["–"] * len(header)], colLabels=header, loc="upper left", cellLoc="center",
                 colLoc="center", colWidths=widths)
    t.auto_set_font_size(False)
    t.set_fontsize(fontsize)
    t.scale(1.0, row_scale)
    for (r, _c), cell in t.get_celld().items():
        cell.set_linewidth(0.3)
        if r == 0:
            cell.set_facecolor("0.9")
    fig = ax.figure
    renderer = fig.canvas.get_renderer()
    size = fontsize
    while size > 5 and _overflowing_cells(t, renderer):
        size -= 0.5
        t.set_fontsize(size)
    return t


def _overflowing_cells(t, renderer) -> list[tuple[int, int]]:
    t.get_window_extent(renderer)  # lays the cells out
    out = []
    for key, cell in t.get_celld().items():
        text = cell.get_text()
        if not text.get_text().strip():
            continue
        if text.get_window_extent(renderer).width > cell.get_window_extent(renderer).width - 1.0:
            out.append(key)
    return out


def _inside_other(ax, axes) -> bool:
    """A colour bar or secondary axis: drawn beside its parent axes, which it may touch."""
    return ax.get_label() == "<colorbar>" or any(ax in getattr(o, "child_axes", ()) for o in axes)


def layout_problems(fig, margin_mm: float = MARGIN_MM) -> list[str]:
    """What is wrong with a page's layout: each text outside the margins, each page-level text (title,
    subtitle, caption, footer) overlapping another or an axes' drawn area, each table cell whose text
    overflows it, each table running into the footer.  Empty when the page is clean."""
    from matplotlib.table import Table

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
    for tab in fig.findobj(Table):
        for key in _overflowing_cells(tab, renderer):
            problems.append(f"text overflows its table cell {key}: {tab.get_celld()[key].get_text().get_text()[:40]!r}")
        if tab.get_window_extent(renderer).y0 < FOOTER_TOP * H - 1:
            problems.append("a table runs into the footer")
    return problems
