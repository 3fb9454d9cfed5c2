"""scenarios subpackage."""
