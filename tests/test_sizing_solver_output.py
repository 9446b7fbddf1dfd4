"""The solver-output silencer: nothing a solver prints reaches the terminal or pytest's capture."""

import os
import sys

import numpy as np

from hybriddesign.optim.silence import silenced
from hybriddesign.sizing.optimise import mixed_integer_search
from hybriddesign.sizing.space import SizingSpace
from tests.test_sizing import OPTIONS, TABLES


def test_silenced_drops_python_and_c_level_output_and_restores_both(capfd):
    with silenced():
        print("python stdout")
        print("python stderr", file=sys.stderr)
        os.write(1, b"fd 1\n")
        os.write(2, b"fd 2\n")
    print("after")
    os.write(2, b"after fd 2\n")
    out, err = capfd.readouterr()
    assert (out, err) == ("after\n", "after fd 2\n")


def test_mixed_integer_search_prints_nothing(capfd):
    """Bonmin's node log and CasADi's warnings do not land in the captured output."""
    space = SizingSpace.from_tables(TABLES, rotor_counts=(6, 8), fuel_masses=np.linspace(0.5, 3.0, 6), payloads=(1.0,))
    result = mixed_integer_search(space, OPTIONS)
    assert result.design is not None
    assert capfd.readouterr() == ("", "")
