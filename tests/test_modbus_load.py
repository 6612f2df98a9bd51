"""The benchmark's Modbus load generator (host.modbus_load): paced clients staggered over the
period, and two servers loaded in turns from one generator."""

import asyncio
import struct

import pytest

from host.modbus_load import run, send_at, slot, time_in_slots


def test_staggered_clients_send_one_request_every_share_of_the_period():
    rate_total, n = 4000.0, 8
    times = sorted(send_at(0.0, k, rate_total / n, i / n) for i in range(n) for k in range(5))
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert all(g == pytest.approx(1.0 / rate_total) for g in gaps)


def test_lockstep_clients_send_in_bursts():
    times = [send_at(0.0, 3, 500.0, 0.0) for _ in range(8)]
    assert len(set(times)) == 1 and times[0] == pytest.approx(3 / 500.0)


def test_turns_alternate_and_share_the_time():
    assert [slot(t, 0.0, 0.5, 2) for t in (0.0, 0.49, 0.5, 0.99, 1.0, 1.7)] == [0, 0, 1, 1, 0, 1]
    assert slot(5.0, 0.0, 0.5, 1) == 0 and slot(5.0, 0.0, 0.0, 2) == 0
    a, b = time_in_slots(0.0, 2.25, 0.5, 2)
    assert a == pytest.approx(1.25) and b == pytest.approx(1.0)
    assert time_in_slots(1.0, 3.0, 0.5, 1) == [2.0]


async def _answering_server(counts, i):
    """A minimal Modbus TCP answer to every request (its transaction id, a 2-register read)."""
    async def handle(reader, writer):
        try:
            while True:
                head = await reader.readexactly(7)
                tid, _, length, unit = struct.unpack(">HHHB", head)
                await reader.readexactly(length - 1)
                counts[i] += 1
                writer.write(struct.pack(">HHHBBBHH", tid, 0, 7, unit, 3, 4, 0, 0))
                await writer.drain()
        except (asyncio.IncompleteReadError, ConnectionError):
            writer.close()
    return await asyncio.start_server(handle, "127.0.0.1", 0)


def test_two_servers_loaded_in_turns_get_the_paced_load_half_each():
    async def go():
        counts = [0, 0]
        servers = [await _answering_server(counts, i) for i in range(2)]
        ports = [s.sockets[0].getsockname()[1] for s in servers]
        try:
            res = await run("127.0.0.1", ports, clients=4, seconds=1.0, rate=800.0,
                            slice_s=0.1)
        finally:
            for s in servers:
                s.close()
        return counts, res

    counts, res = asyncio.run(go())
    assert res["errors"] == 0 and res["slice_s"] == 0.1
    a, b = res["ports"]
    # 800 requests/s for 1 s, in turns of 0.1 s: some 400 on each, each served where it went
    assert [a["requests"], b["requests"]] == counts
    assert 300 <= a["requests"] <= 460 and 300 <= b["requests"] <= 460
    assert a["requests_per_s"] == pytest.approx(800.0, rel=0.2)
    assert b["requests_per_s"] == pytest.approx(800.0, rel=0.2)
    assert res["requests"] == a["requests"]      # the first port's figures at the top level


def test_bad_ports_are_refused_with_a_message(capsys):
    from host.modbus_load import main
    with pytest.raises(SystemExit) as e:
        main(["--ports", "5020,x"])
    assert e.value.code == 2 and "--ports takes port numbers" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--port", "70000"])


def test_a_server_that_is_not_there_counts_as_errors_not_a_traceback():
    from host.net import free_loopback_port
    res = asyncio.run(run("127.0.0.1", [free_loopback_port()], clients=2, seconds=0.2,
                          rate=100.0))
    assert res["errors"] == 2 and res["requests"] == 0 and res["p99_ms"] == 0.0
    assert res["error_kinds"] == {"connect": 2}


def test_exception_answers_are_counted_with_their_code_and_port_and_the_load_goes_on():
    async def go():
        async def handle(reader, writer):
            try:
                while True:
                    tid, _, length, unit = struct.unpack(">HHHB", await reader.readexactly(7))
                    await reader.readexactly(length - 1)
                    writer.write(struct.pack(">HHHBBB", tid, 0, 3, unit, 0x83, 6))   # busy
            except (asyncio.IncompleteReadError, ConnectionError):
                writer.close()
        srv = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = srv.sockets[0].getsockname()[1]
        try:
            return port, await run("127.0.0.1", [port], clients=1, seconds=0.2, rate=50.0)
        finally:
            srv.close()

    port, res = asyncio.run(go())
    assert res["requests"] >= 5 and res["errors"] == res["requests"]
    assert res["error_kinds"] == {f"exception 06 from port {port}": res["requests"]}


def test_the_bare_loop_gives_its_samples_for_a_pooled_p99():
    # the bench pools every cycle of several bare-loop runs into one p99, as it pools ours
    from host.bench_baselines import bare_loop
    from host.runtime import percentile
    r = bare_loop(0.5, skip_s=0.1, samples=True)
    lat = r["lateness_ns"]
    assert len(lat) == r["cycles"] >= 35 and all(x >= 0 for x in lat)
    assert r["lateness_p99_ms"] == round(percentile(sorted(lat), 99) / 1e6, 4)
    assert "lateness_ns" not in bare_loop(0.1)
