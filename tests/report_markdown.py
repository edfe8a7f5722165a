"""Read the claims and tables back out of a report.md (shared by the report's tests)."""


def claims(md: str) -> dict[str, tuple[str, str]]:
    """The claims section: claim -> (verdict, evidence)."""
    block = md.split("## The paper's claims, measured\n\n", 1)[1].split("\n\n")[0]
    rows = [line.strip("|").split(" | ") for line in block.splitlines()[2:]]
    return {r[0].strip(): (r[1].strip(" *"), r[2].strip()) for r in rows}


def table(md: str, title: str) -> list[list[str]]:
    """The body rows of the table under ``## title``, as lists of cell strings."""
    block = md.split(f"## {title}\n", 1)[1].strip().split("\n\n")[0]
    return [[c.strip() for c in line.strip("|").split(" | ")] for line in block.splitlines()[2:]]
