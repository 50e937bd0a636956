def counted(n, noun):
    """'1 run', '2 runs': a count and its noun, plural unless the count is 1."""
    return f"{n} {noun}{'' if n == 1 else 's'}"
