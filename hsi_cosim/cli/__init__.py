"""The hsi-cosim command line.

Exit status: 0 on success; 2 for bad input (one line on stderr naming the file
or option and what was expected, nothing written); 1 for a simulation that
failed (the message names the instance, the time and the cause; the partial
results are written); 128 + the signal number for a run interrupted by SIGINT
(130), SIGTERM (143) or SIGHUP (129), whose results up to that point are written.

``parser`` (one function per subcommand adds it), ``options`` (option types and
shared option groups), ``commands`` (one function per subcommand runs it); this
module dispatches and maps errors to exit statuses.
"""
from __future__ import annotations

import atexit
import os
import sys
from pathlib import Path

from fmu_build import UnsupportedLibrary
from hsi_cosim.cli.commands import output_folder
from hsi_cosim.cli.options import UsageError
from hsi_cosim.cli.parser import parser
from hsi_cosim.engine.interrupt import Interrupted, signals_caught
from hsi_cosim.errors import InputError


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
    except UsageError as exc:
        print(f"hsi-cosim: error: {exc}", file=sys.stderr)
        return 2
    with signals_caught() as args.interruption:
        try:
            args.fmu_dir = _fmu_dir(args.fmu_dir)
            code = args.func(args)
            late = args.interruption
            if late.signum is not None and code == 0:  # after the run, while its results were written
                print(f"hsi-cosim: interrupted by {late.name} after the run; its results are written in full",
                      file=sys.stderr)
                return late.exit_status
            return code
        except (InputError, UnsupportedLibrary) as exc:
            print(f"hsi-cosim: error: {exc}", file=sys.stderr)
            return 2
        except Interrupted as exc:
            print(f"hsi-cosim: {exc} before the run; nothing written", file=sys.stderr)
            return 128 + exc.signum
        except BrokenPipeError:  # e.g. `hsi-cosim info SwarmPlant | head -5`
            sys.stdout = open(os.devnull, "w")  # nothing more reaches the closed pipe
            return 0


def _fmu_dir(option: str | None) -> str:
    """The FMU folder every command builds into and reads from: --fmu-dir, else $HSI_COSIM_FMU_DIR, else the
    cache; checked before anything is built (an empty name would build into the working folder)."""
    from fmu_build import FMU_DIR_VARIABLE, default_fmu_dir

    if option is not None:
        if not option.strip():
            raise InputError("--fmu-dir", "", "is empty; expected the folder for the built FMUs")
        return str(output_folder("--fmu-dir", Path(option).expanduser()))
    try:
        return str(output_folder(f"${FMU_DIR_VARIABLE}", default_fmu_dir()))
    except ValueError as exc:
        raise InputError(f"${FMU_DIR_VARIABLE}", "", str(exc).removeprefix(f"${FMU_DIR_VARIABLE} ")) from None


def entry() -> None:
    """Console script: main(), then leave without tearing the interpreter down.

    The pythonfmu libraries stay loaded for the life of the process (see
    hsi_cosim.engine.fmu.FmuInstance.close); tearing the interpreter down with them
    loaded can abort in their destructors after all work is done (seen for FMUs
    loaded from an SSP archive). Every file is written and closed by now.
    """
    with signals_caught() as late:  # a signal after main() has returned: answered, not a traceback
        code = main()
        sys.stdout.flush()
        sys.stderr.flush()
        atexit._run_exitfuncs()  # our own clean-up (extracted FMUs) still runs
    if late.signum is not None and code == 0:
        code = late.exit_status
    os._exit(code)


if __name__ == "__main__":
    entry()
