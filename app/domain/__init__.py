"""Pure domain code: fields, navigation, algorithms, experiments. No HTTP, no DB, no Ray."""
