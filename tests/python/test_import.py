import uwcore


def test_version_is_the_crate_version() -> None:
    # Property: the package imports and reports a semantic version string.
    parts = uwcore.__version__.split(".")
    assert len(parts) == 3 and all(p.isdigit() for p in parts)
