from services.commands import CommandTable, PendingCommand


def test_release_is_by_identity_and_ended_ids_are_remembered(qtbot):
    table = CommandTable(retired_kept=2)
    a, b = PendingCommand(1, "MOVEL"), PendingCommand(1, "POSE")
    table.add(a)
    assert 1 in table and len(table) == 1 and table.get(1) is a
    assert not table.release(b)          # another command under a reused id
    assert table.release(a) and 1 not in table
    assert table.retired_kind(1) == "MOVEL"
    table.add(b)                          # the id is in flight again, no longer retired
    assert table.retired_kind(1) is None


def test_drain_releases_everything_and_old_ids_are_forgotten(qtbot):
    table = CommandTable(retired_kept=2)
    cmds = [PendingCommand(i, f"K{i}") for i in (1, 2, 3)]
    for c in cmds:
        table.add(c)
    assert table.drain() == cmds and len(table) == 0
    assert table.retired_kind(1) is None  # only the newest two are kept
    assert (table.retired_kind(2), table.retired_kind(3)) == ("K2", "K3")
