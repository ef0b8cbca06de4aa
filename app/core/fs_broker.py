"""kombu's filesystem transport with atomic message writes (the embedded, Redis-less broker).

kombu 5.x's `filesystem` channel opens the message file under its final name and writes it
afterwards, while a consumer moves and reads files without a lock. A consumer can therefore read an
empty file, and the worker dies with `Unrecoverable error: JSONDecodeError` (seen in about one of
three starts under load). Here a message is written under a name the consumer ignores, then renamed
into place with `os.replace`, which is atomic on one filesystem.
"""

from __future__ import annotations

import os
import uuid
from time import monotonic
from typing import Any

from kombu.exceptions import ChannelError
from kombu.transport import filesystem
from kombu.utils.encoding import str_to_bytes
from kombu.utils.json import dumps


class Channel(filesystem.Channel):
    # kombu's own AbstractChannel._put(queue, message) and filesystem.Channel._put(queue, payload, **kwargs)
    # disagree, so no signature satisfies both supertypes.
    def _put(self, queue: Any, payload: Any, **kwargs: Any) -> None:  # type: ignore[override]
        """Put a message on `queue`: write a hidden temporary file, then rename it into the queue."""
        name = f"{int(round(monotonic() * 1000))}_{uuid.uuid4()}.{queue}.msg"
        final = os.path.join(self.data_folder_out, name)
        temporary = os.path.join(self.data_folder_out, f".{name}.part")
        try:
            with open(temporary, "wb") as handle:
                handle.write(str_to_bytes(dumps(payload)))
            os.replace(temporary, final)
        except OSError as exc:
            raise ChannelError(f"Cannot add file {final!r} to directory") from exc


class Transport(filesystem.Transport):
    Channel = Channel
