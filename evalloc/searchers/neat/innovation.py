"""Historical markings: innovation numbers and node ids for structural mutations.

NEAT gives every new connection gene a global innovation number so that crossover and
the compatibility distance can line genes up without topological analysis (Stanley
and Miikkulainen 2002, section 3.2; Whiteson and Stone 2006, section 2.2). The same
structural mutation occurring more than once in one generation gets the same
numbers: the same new link ``(source, target)`` the same innovation, and the split of
the same connection the same new node and the same two innovations. The record of the
generation's mutations is cleared when the next generation is bred.
"""

from __future__ import annotations


class InnovationTracker:
    """Hands out innovation numbers and hidden-node ids, shared within a generation.

    Args:
        next_innovation: the first innovation number not yet used.
        next_node_id: the first node id not yet used (inputs and outputs take the ids
            below it).
    """

    def __init__(self, next_innovation: int, next_node_id: int) -> None:
        self.next_innovation = next_innovation
        self.next_node_id = next_node_id
        self._links: dict[tuple[int, int], int] = {}
        self._splits: dict[int, tuple[int, int, int]] = {}

    def new_generation(self) -> None:
        """Forget this generation's mutations; numbers keep counting up."""
        self._links.clear()
        self._splits.clear()

    def link(self, source: int, target: int) -> int:
        """The innovation number of a new connection ``source -> target``."""
        key = (source, target)
        innovation = self._links.get(key)
        if innovation is None:
            innovation = self._links[key] = self._take_innovation()
        return innovation

    def split(self, innovation: int, source: int, target: int) -> tuple[int, int, int]:
        """Numbers for a new node splitting the connection ``innovation``.

        Args:
            innovation: the split connection's innovation number.
            source, target: its end nodes.

        Returns:
            ``(node_id, innovation of source -> node, innovation of node -> target)``.
        """
        numbers = self._splits.get(innovation)
        if numbers is None:
            node = self.next_node_id
            self.next_node_id += 1
            into, out_of = self._take_innovation(), self._take_innovation()
            self._links[(source, node)] = into
            self._links[(node, target)] = out_of
            numbers = self._splits[innovation] = (node, into, out_of)
        return numbers

    def _take_innovation(self) -> int:
        innovation = self.next_innovation
        self.next_innovation += 1
        return innovation
