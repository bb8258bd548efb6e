"""Route planning on the database: A* (category BOT) and IIA* (docs/algorithm.md)."""
