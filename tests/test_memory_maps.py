"""A long session does not run XLA out of memory maps (issue 39.6): every fit first
empties the caches when the process holds more than half of vm.max_map_count."""

import logging

import pytest

from granular_hammer import caches


def test_the_maps_are_counted_and_the_caches_cleared_past_the_share(monkeypatch, caplog):
    counts = caches.memory_maps()
    if counts is None:
        pytest.skip("no /proc/self/maps here")
    held, allowed = counts
    assert 0 < held < allowed
    cleared = []
    monkeypatch.setattr(caches, "clear_caches", lambda jax_caches=False: cleared.append(
        jax_caches))
    assert not caches.relieve_memory_maps(share=0.99)  # a test process is far below
    assert cleared == []
    with caplog.at_level(logging.INFO, logger="granular_hammer"):
        assert caches.relieve_memory_maps(share=held / allowed / 2)
    assert cleared == [True]  # JAX's caches too: they hold most compiled programs
    assert "memory maps" in caplog.text


def test_every_fit_goes_through_the_guard(monkeypatch):
    import granular_hammer.inference.fit as fit

    calls = []
    monkeypatch.setattr(fit, "relieve_memory_maps", lambda: calls.append(1))
    monkeypatch.setattr(fit, "prepare", lambda *a: (_ for _ in ()).throw(RuntimeError("stop")))
    with pytest.raises(RuntimeError, match="stop"):
        fit.infer(None)
    assert calls == [1]
