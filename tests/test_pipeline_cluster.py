"""The local cluster: single-threaded spawned worker processes with the worker environment, and a
dashboard that moves to a free port when :8787 (here: any chosen port) is taken."""

import socket
import urllib.request

from distributed import Client

from workers.cluster import MMAP_THRESHOLD_BYTES, start_local_cluster


def worker_facts():
    import os
    import sys

    import numba

    return {name: os.environ.get(name) for name in ("NUMBA_CACHE_DIR", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS",
                                                    "OPENBLAS_NUM_THREADS", "MALLOC_MMAP_THRESHOLD_",
                                                    "MALLOC_TRIM_THRESHOLD_")} | {
        "numba_threads": numba.config.NUMBA_NUM_THREADS, "numba_cache": numba.config.CACHE_DIR,
        # a forked child would inherit the parent's memory, and with it this test's marker
        "inherited_memory": hasattr(sys.modules.get("workers.cluster"), "_test_marker"), "pid": os.getpid(),
    }


def test_local_cluster_workers_and_a_taken_dashboard_port(tmp_path, monkeypatch):
    import workers.cluster

    monkeypatch.setenv("TBTSS_NUMBA_CACHE_DIR", str(tmp_path / "kernels"))
    monkeypatch.setattr(workers.cluster, "_test_marker", True, raising=False)
    with socket.socket() as taken:
        taken.bind(("", 0))
        taken.listen()
        port = taken.getsockname()[1]
        cluster = start_local_cluster(2, dashboard_port=port)
        try:
            with Client(cluster) as client:
                info = client.scheduler_info(n_workers=-1)["workers"]
                assert len(info) == 2 and {w["nthreads"] for w in info.values()} == {1}
                facts = list(client.run(worker_facts).values())
                link = client.dashboard_link
                assert f":{port}/" not in link            # moved off the taken port
                with urllib.request.urlopen(link, timeout=10) as page:
                    assert page.status == 200
        finally:
            cluster.close()
    assert len({f["pid"] for f in facts}) == 2              # separate processes
    from tbtss_core.numba_cache import source_stamp

    for fact in facts:   # the folder of this source state under the one given (tbtss_core/numba_cache.py)
        assert fact["NUMBA_CACHE_DIR"] == fact["numba_cache"] == str(tmp_path / "kernels" / source_stamp())
        assert fact["NUMBA_NUM_THREADS"] == fact["OMP_NUM_THREADS"] == fact["OPENBLAS_NUM_THREADS"] == "1"
        assert fact["numba_threads"] == 1
        assert fact["MALLOC_MMAP_THRESHOLD_"] == str(MMAP_THRESHOLD_BYTES) and fact["MALLOC_TRIM_THRESHOLD_"]
        assert not fact["inherited_memory"]               # spawned, not forked
