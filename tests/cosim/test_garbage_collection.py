import gc

from cosim.garbage_collection import startup_objects_frozen
from tests.finalised_at_exit import exit_output


def test_objects_alive_at_the_start_are_frozen_until_the_outermost_block_ends():
    alive = [object() for _ in range(100)]
    assert gc.get_freeze_count() == 0
    with startup_objects_frozen():
        assert gc.get_freeze_count() >= len(alive)
        with startup_objects_frozen():
            pass
        # the inner block does not thaw the outer's, which would empty the frozen set; the
        # count itself may shrink meanwhile, as frozen objects are freed (by tqdm's monitor
        # thread, which an earlier test's progress bar started), so it is not compared exactly
        assert gc.get_freeze_count() >= len(alive)
    assert gc.get_freeze_count() == 0


def test_an_error_in_the_block_still_thaws():
    try:
        with startup_objects_frozen():
            raise ValueError("boom")
    except ValueError:
        pass
    assert gc.get_freeze_count() == 0


def test_a_freeze_the_caller_made_is_left_in_place():
    gc.freeze()
    try:
        before = gc.get_freeze_count()
        with startup_objects_frozen():
            pass
        assert gc.get_freeze_count() == before
    finally:
        gc.unfreeze()


def test_after_no_collection_at_exit_the_exit_makes_no_collector_pass():
    assert exit_output("keep_a_cycle_until_exit()") == "finalised"     # without it, the exit's pass finalises it
    assert exit_output("keep_a_cycle_until_exit()\n"
                       "from cosim.garbage_collection import no_collection_at_exit; no_collection_at_exit()") == ""
