"""No import cycle between the project's modules. Every import counts: at the top, inside a
function (a lazy import hides a cycle, it does not end it) and under TYPE_CHECKING. The
acyclic_siblings contract in pyproject.toml (lint-imports) already catches cycles between child
packages; this adds the ones through a package's own module or `__init__` (services.control ->
services.control.policy -> services.control) and names the line of every import on the way round."""
import grimp

PACKAGES = ("common", "services", "sim_bridge", "deploy")


def cycles(graph) -> list[tuple[str, ...]]:
    """Each import that leads back to its importer, as the shortest way round, (a, b, ..., a) from
    its first module; once per set of modules."""
    found = {}
    for a in sorted(graph.modules):
        for b in sorted(graph.find_modules_directly_imported_by(a) - {a}):
            back = graph.find_shortest_chain(importer=b, imported=a)
            if back:
                ring = (a, *back[:-1])
                i = ring.index(min(ring))
                found.setdefault(frozenset(ring), ring[i:] + ring[:i] + (ring[i],))
    return sorted(found.values())


def _render(graph, cycle: tuple[str, ...]) -> str:
    steps = []
    for a, b in zip(cycle, cycle[1:], strict=False):
        lines = sorted({d["line_number"] for d in graph.get_import_details(importer=a, imported=b)})
        steps.append(f"{a} (line {', '.join(map(str, lines))}) -> ")
    return "".join(steps) + cycle[-1]


def _graph():
    return grimp.build_graph(*PACKAGES, cache_dir=None)


def test_no_module_imports_itself_through_others():
    graph = _graph()
    found = cycles(graph)
    assert not found, "import cycles (each module, at the line that imports the next):\n" + "\n".join(
        _render(graph, c) for c in found)


def test_the_search_finds_every_cycle_once():
    graph = grimp.ImportGraph()
    for a, b in (("p.a", "p.b"), ("p.b", "p.c"), ("p.c", "p.a"), ("p.b", "p.a"), ("p.c", "p.d"), ("p.e", "p.f"),
                 ("p.f", "p.e"), ("p.g", "p.g")):
        graph.add_import(importer=a, imported=b)
    assert cycles(graph) == [("p.a", "p.b", "p.a"), ("p.a", "p.b", "p.c", "p.a"), ("p.e", "p.f", "p.e")]
