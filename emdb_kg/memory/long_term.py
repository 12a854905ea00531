"""The long-term memory as one class, composed of the subpackage's parts."""

from __future__ import annotations

from emdb_kg.memory.files import FileMethods
from emdb_kg.memory.nodes import NodeWriters
from emdb_kg.memory.queries import QueryMethods

__all__ = ["LongTermMemory"]


class LongTermMemory(NodeWriters, QueryMethods, FileMethods):
    """The e-MDB long-term memory as an RDF graph.

    Args:
        backend: the name of a registered backend: ``"oxigraph"`` (default),
            ``"memory"``, ``"sparql"`` or one added with
            :func:`~emdb_kg.memory.register_backend`.
        path: for ``oxigraph``, a folder to keep the store on disk (RocksDB);
            in memory when omitted.
        endpoint: for ``sparql``, the endpoint's base URL (``/query`` and
            ``/update`` are appended unless the URL already names them).
        run_id: names this memory's instances, which live under
            ``https://w3id.org/emdb-kg/memory/<run_id>/``; it also names the
            graph the memory lives in, unless ``graph`` does.
        graph: names the graph the memory lives in
            (``https://w3id.org/emdb-kg/memory/<graph>/``) when it differs from
            ``run_id``: on a store shared by many runs, each run's own graph,
            while runs of one method and seed keep the same instance IRIs.
        timeout: for ``sparql``, seconds a request may wait to connect, and then
            for each read of the answer.
        retries: for ``sparql``, how many times a failed request is tried again
            (see :mod:`emdb_kg.memory.remote` for which failures are).

    Every node gets an IRI (no blank nodes, which remote stores refuse).
    ``version`` counts every write; ``structure_version`` only those that may
    change which nodes exist and how they link (not a confidence, a learned
    mark, a containment estimate or a discarded pair, which annotate), so a
    compiled view of the structure knows when to rebuild.

    The parts: :class:`~emdb_kg.memory.base.MemoryBase` opens the store and
    applies versioned writes; :class:`~emdb_kg.memory.nodes.NodeWriters` adds
    the typed nodes and links; :class:`~emdb_kg.memory.queries.QueryMethods`
    runs SPARQL and SHACL; :class:`~emdb_kg.memory.files.FileMethods` saves
    and loads files.
    """
