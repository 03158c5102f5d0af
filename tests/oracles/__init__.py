"""Independent references the tests compare the package with (not shipped in the wheel).

Importable as ``oracles`` from any test module: pytest's default ("prepend") import mode puts
tests/ on sys.path, because tests/ has a conftest.py and no __init__.py.
"""
