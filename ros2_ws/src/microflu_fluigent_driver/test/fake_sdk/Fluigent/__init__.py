"""Test-only stand-in for the vendor's ``Fluigent`` package (see ``Fluigent.SDK``)."""
