"""What the FMUs assume of pythonfmu's and pythonfmu3's internals, in one place.

The FMUs are built on, and run with, one release of each library (RELEASES; pyproject.toml pins them):
``fmu_build.build.check_library`` refuses another one at build time, and each FMU's binary refuses, at
its first instantiation, a Python environment whose library is not the release the binary was built with
(fmu_build/native/pythonfmu_contract.h, given the release by fmu_build/native.py). ASSUMPTIONS lists each
thing the code relies on, where, and the test that fails when it stops holding (``tests/test_contract.py``
checks that every test named exists). docs/fmus.md, "pythonfmu's faults, worked around", tells the story.
"""
from __future__ import annotations

from typing import NamedTuple

RELEASES = {2: ("pythonfmu", "0.7.0"), 3: ("pythonfmu3", "0.3.4")}  # FMI version: (library, release)


class Assumption(NamedTuple):
    what: str
    where: tuple[str, ...]  # the files that rely on it (and what in them)
    test: str  # tests/<file>.py::<test function>


ASSUMPTIONS = (
    Assumption("the host's component is pythonfmu's component pointer, which the loader keeps as its record's "
               "first field and puts back in the first argument register before jumping into pythonfmu",
               ("fmu_build/native/loader.c (trampolines)", "fmu_build/native/direct.h (_Static_assert)"),
               "tests/test_native.py::test_every_type_runs_twice_in_one_native_process"),
    Assumption("pythonfmu builds the slave synchronously on the instantiating thread, so the offer of direct "
               "access is found under that thread's ident",
               ("components/fmus/access.py (offer_direct_access)", "fmu_build/native/direct.c (open_slot)"),
               "tests/test_native.py::test_every_type_at_once_from_threads_of_a_native_process"),
    Assumption("the slave's log_queue is a list that pythonfmu empties into the host's logger after each of its "
               "calls, so an empty setReal passes on what a direct call logged",
               ("fmu_build/native/wrapped.c (hsi_flush_log)", "components/fmus/access.py (DirectAccess.log_queue)"),
               "tests/test_paths.py::test_the_direct_path_and_pythonfmus_answer_every_call_alike"),
    Assumption("the offer's fields are read by position in C (DirectAccess, protocol 6)",
               ("components/fmus/access.py (DirectAccess)", "fmu_build/native/direct.c (take_offer)"),
               "tests/test_native.py::test_each_instance_says_which_path_serves_it_once_where_logging_is_on"),
    Assumption("finalizePythonInterpreter, run from pythonfmu's library destructor after exit() freed its shared "
               "pointer, is a use after free unless the loader's exit handler calls it first",
               ("fmu_build/native/loader.c (finish)",),
               "tests/test_native.py::test_exit_reads_no_freed_memory"),
    Assumption("after a Python exception pythonfmu releases its references to the class, the instance and the "
               "log queue, and again at free: one extra reference each balances it",
               ("components/fmus/guard.py", "components/fmus/slave_base.py (DOUBLE_RELEASE_ON_ERROR)",
                "components/fmus/slave_base3.py (DOUBLE_RELEASE_ON_ERROR)"),
               "tests/test_fmus.py::test_a_refused_parameter_leaves_the_shared_interpreter_intact"),
    Assumption("pythonfmu 0.7.0 runs the FMI 2.0 script again at every instantiation and releases a reference to "
               "its globals that it never took",
               ("fmu_build/build.py (_KEEP_GLOBALS)", "components/fmus/slave_base.py (keep_globals)"),
               "tests/test_native.py::test_fmi2_scripts_keep_the_reference_pythonfmu_releases"),
    Assumption("pythonfmu 0.7.0 keeps a list of the __mro__ of every class the script binds at each "
               "instantiation, with bytes copies of their reprs and names, and puts the resources folder on "
               "sys.path again with a reference it never releases: the entry script binds a stand-in M of two "
               "entries, the slave drops the repeated path and that reference",
               ("fmu_build/build.py (_ENTRY)", "components/fmus/slave_base.py (entry_class, HsiSlave.__init__)"),
               "tests/test_native.py::test_instance_after_instance_the_resident_set_stays_bounded"),
    Assumption("pythonfmu's findClass crashes on a resources folder without the model's script, and pythonfmu3 "
               "on a script that raises on import: the loader checks (and for FMI 3.0 imports) it first",
               ("fmu_build/native/loader.c (script_present)",),
               "tests/test_native.py::test_a_model_script_that_does_not_import_is_refused_in_one_line"),
    Assumption("pythonfmu (FMI 2.0) says why an instantiation failed only with loggingOn true",
               ("fmu_build/native/loader.c (fmi2Instantiate asks again)",),
               "tests/test_native.py::test_a_model_that_cannot_be_made_is_named_in_one_line_with_logging_off"),
)


__all__ = ["ASSUMPTIONS", "RELEASES", "Assumption"]
