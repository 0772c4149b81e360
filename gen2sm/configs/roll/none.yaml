# No roll search (the default): the query is scored as taken.
