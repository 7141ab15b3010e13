"""Tabs of the dashboard opened and checked through viser's protocol (the tests of serving)."""

from __future__ import annotations

import asyncio

from benchmarks.bench_load import Q22_LABEL, ViserClient, expected_gains

__all__ = ["change_and_check", "open_tabs"]


async def open_tabs(
    url: str,
    n: int | None = None,
    cookies: list[str] | None = None,
    storages: list[dict[str, str]] | None = None,
) -> list[ViserClient]:
    """``n`` tabs (or one per cookie in ``cookies``), each connected, with its first results and
    its server noted in its localStorage (``storages``: what each tab's browser held before)."""
    heads = [{"Cookie": ck} for ck in cookies] if cookies is not None else [{} for _ in range(n or 0)]
    conns = [
        ViserClient(url, headers=h, storage=dict(storages[k]) if storages else {})
        for k, h in enumerate(heads)
    ]
    await asyncio.gather(*(c.connect() for c in conns))
    assert all(await asyncio.gather(*(c.ready() for c in conns)))
    assert all(await asyncio.gather(*(c.wait_for(lambda c=c: c.storage_sets > 0) for c in conns)))
    return conns


async def change_and_check(conns: list[ViserClient], values: list[float]) -> None:
    """Each tab sends its own q22; each must show the gains of a fresh design of its own value."""
    texts = {v: t for t, v in expected_gains(values).items()}
    for c, v in zip(conns, values, strict=True):
        await c.set_value(Q22_LABEL, str(v))
    ok = await asyncio.gather(
        *(
            c.wait_for(lambda c=c, v=v: c.gains[-1].text == texts[v], 30.0)
            for c, v in zip(conns, values, strict=True)
        )
    )
    assert all(ok), [c.gains[-1].text[:60] for c in conns]
