"""The error hierarchy: one base class, its former spelling still importable."""
from difface_usd import errors


def test_every_user_error_is_a_diffaceerror_and_the_old_name_is_the_same_class():
    assert errors.DifaceError is errors.DiffaceError
    subclasses = [getattr(errors, n) for n in dir(errors) if n.endswith("Error") and n not in ("DiffaceError", "DifaceError")]
    assert len(subclasses) >= 7 and all(issubclass(c, errors.DiffaceError) for c in subclasses)
    assert errors.DiffaceError.exit_code == 2
