# No initializer (the default): the search starts from its own grid.
