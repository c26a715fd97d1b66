"""Unit tests of targeting_core.domains' shared-memory cleanup (a folder stands in for /dev/shm)."""

from targeting_core import domains


def test_only_stale_segments_are_removed_never_ports_or_files_in_use(tmp_path, monkeypatch):
    monkeypatch.setattr(domains, "_SHM", tmp_path)
    (tmp_path / "fastrtps_old").write_text("")
    before = domains.shm_snapshot()
    new = ["fastrtps_82b277607b00a61b", "fastrtps_82b277607b00a61b_el", "fastrtps_port7411", "fastrtps_port7411_el",
           "sem.fastrtps_port7411_mutex", "fastrtps_aaaa0000bbbb1111", "unrelated"]
    for name in new:
        (tmp_path / name).write_text("")
    monkeypatch.setattr(domains, "shm_in_use", lambda: {"fastrtps_aaaa0000bbbb1111"})
    removed = domains.remove_new_shm(before)
    assert removed == ["fastrtps_82b277607b00a61b", "fastrtps_82b277607b00a61b_el"]
    left = {p.name for p in tmp_path.iterdir()}
    assert left == {"fastrtps_old", "fastrtps_port7411", "fastrtps_port7411_el", "sem.fastrtps_port7411_mutex",
                    "fastrtps_aaaa0000bbbb1111", "unrelated"}
