"""Pages drawn in parallel (mavctl.report_render): the same pages, text for text, as one process draws
them; the same bytes on every parallel run (the file identifier comes from the content); the split into
contiguous runs covers every maker once, in order; a page that fails in a worker is one clear error."""

from __future__ import annotations

import multiprocessing as mp

import pytest
from pypdf import PdfReader

from mavctl import report_render
from mavctl.evidence import gather
from mavctl.report import render
from mavctl.scenarios import load_scenarios

pytestmark = pytest.mark.skipif("fork" not in mp.get_all_start_methods(), reason="needs the fork start method")


@pytest.fixture(scope="module")
def small():
    scenarios = [s for s in load_scenarios() if s.name in ("step_x", "gust_head_on")]
    return gather("fruit_fly", ["lqr"], fidelities=("linear",), scenarios=scenarios,
                  monte_carlo_samples=0, envelope=False, performance_samples=0, time_steps=False)


def _texts(path):
    return [p.extract_text() for p in PdfReader(path).pages]


def test_parallel_pages_equal_the_serial_ones_and_are_reproducible(small, tmp_path):
    n1 = render(small, tmp_path / "serial.pdf", 1)
    n2 = render(small, tmp_path / "parallel.pdf", 2)
    render(small, tmp_path / "again.pdf", 2)
    assert n1 == n2 == len(PdfReader(tmp_path / "serial.pdf").pages)
    serial, parallel = _texts(tmp_path / "serial.pdf"), _texts(tmp_path / "parallel.pdf")
    assert serial == parallel
    assert f"page {n1} of {n1}" in parallel[-1] and "page 1 of" in parallel[0]
    assert (tmp_path / "parallel.pdf").read_bytes() == (tmp_path / "again.pdf").read_bytes()
    meta = PdfReader(tmp_path / "parallel.pdf").metadata
    assert meta["/Title"] == "mavctl design report: fruit_fly" and meta["/Producer"] == "mavctl"


@pytest.mark.parametrize("costs, parts", [([1.0] * 9 + [5.0] * 4, 2), ([1.0] * 9 + [5.0] * 4, 3), ([1.0], 4),
                                          ([5.0, 1.0, 1.0], 8), ([1.0] * 4, 1)])
def test_the_split_covers_every_maker_once_in_order(costs, parts):
    runs = report_render._split(costs, parts)
    assert [i for r in runs for i in r] == list(range(len(costs)))
    assert 1 <= len(runs) <= min(parts, len(costs)) and all(len(r) for r in runs)
    if parts == 2 and len(costs) == 13:   # about equal cost: 29 units split no worse than 19/10
        assert max(sum(costs[i] for i in r) for r in runs) <= 19


def test_a_page_that_fails_in_a_worker_is_one_clear_error(small, tmp_path, monkeypatch):
    real = report_render.page_makers

    def broken(d):
        makers = real(d)
        makers[-1] = lambda plt: (_ for _ in ()).throw(ValueError("a page could not be drawn"))
        return makers

    monkeypatch.setattr(report_render, "page_makers", broken)
    with pytest.raises(RuntimeError, match="drawing report pages failed in a worker(.|\n)*a page could not be drawn"):
        render(small, tmp_path / "broken.pdf", 2)
