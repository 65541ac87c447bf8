# What the type checker sees of mitsuba (pyproject.toml, [tool.mypy]): every name Any.
# Mitsuba binds its classes when a variant is set, so no static type fits every variant.
from typing import Any

def __getattr__(name: str) -> Any: ...
