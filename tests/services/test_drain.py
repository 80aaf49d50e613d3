from services.drain import drain


class Channel:
    def __init__(self, *items: object) -> None:
        self.items = list(items)

    def try_recv(self) -> object:
        return self.items.pop(0) if self.items else None


def test_drain_takes_at_most_a_batch_of_each_source_in_order_and_survives_errors() -> None:
    seen: list[object] = []
    errors: list[int] = []

    def fail_on_two(item: object) -> None:
        if item == 2:
            raise RuntimeError("bad message")
        seen.append(item)

    first, second = Channel(1, 2, 3, 4), Channel("a")
    sources = [(first, fail_on_two), (second, seen.append)]
    assert drain(sources, 3, lambda: errors.append(1))
    assert seen == [1, 3, "a"] and errors == [1] and first.items == [4]
    assert drain(sources, 3, lambda: errors.append(1)) and seen[-1] == 4
    assert not drain(sources, 3, lambda: errors.append(1))
