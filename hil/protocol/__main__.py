"""``python -m stewart.hil.protocol``: print the tables of ``hil/PROTOCOL.md``."""

from stewart.hil.protocol.tables import budget_markdown, layout_markdown

print(layout_markdown())
print(budget_markdown())
