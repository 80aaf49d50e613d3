import doctest

import shared.docstrings
from shared.core.motion import MotionState
from shared.docstrings import attribute_docs


def test_the_doctest() -> None:
    assert doctest.testmod(shared.docstrings).failed == 0


def test_entries_naming_several_attributes_and_the_end_of_the_section() -> None:
    docs = attribute_docs(MotionState)
    assert docs["last_x_m"] == docs["last_t_s"] == "The last accepted pose."
    assert docs["ref_y_m"] == "Reference point for heading from motion."

    class Two:
        """Summary.

        Attributes:
            a: First, on two
                lines.

        Raises:
            ValueError: not an attribute.
        """

    assert attribute_docs(Two) == {"a": "First, on two lines."}
    assert attribute_docs(int) == {}
