"""kombu's filesystem transport with atomic message writes (the embedded, Redis-less broker).

kombu 5.x's `filesystem` channel opens the message file under its final name and writes it
afterwards, while a consumer moves and reads files without a lock. A consumer can therefore read an
empty file, and the worker dies with `Unrecoverable error: JSONDecodeError` (seen in about one of
three starts under load). Here a message is written under a name the consumer ignores, then renamed
into place with `os.replace`, which is atomic on one filesystem.

Every queue shares one folder, and each worker polls it every `broker_poll_interval_s` (5 ms) for
each queue it consumes. kombu's `_get` sorts every file of every queue and pops names off the front
of the list (quadratic in the folder's size); with a few hundred pictures waiting, the design
worker's polls alone took ~10 % of a core. Here only the names of the asked-for queue are sorted.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from queue import Empty
from time import monotonic
from typing import Any

from kombu.exceptions import ChannelError
from kombu.transport import filesystem
from kombu.utils.encoding import bytes_to_str, str_to_bytes
from kombu.utils.json import dumps, loads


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

    def _get(self, queue: Any, timeout: Any = None) -> Any:
        """The oldest message of `queue` (names start with the publish time in ms), as kombu's `_get`:
        moved out of the folder (so no other consumer takes it), read, then deleted unless processed
        messages are kept."""
        wanted = f"{queue}.msg"
        names = sorted(name for name in os.listdir(self.data_folder_in) if name.partition(".")[2] == wanted)
        processed = self.processed_folder if self.store_processed else tempfile.gettempdir()
        for name in names:
            try:
                shutil.move(os.path.join(self.data_folder_in, name), processed)
            except OSError:  # taken by another consumer meanwhile
                continue
            path = os.path.join(processed, name)
            try:
                with open(path, "rb") as handle:
                    payload = handle.read()
                if not self.store_processed:
                    os.remove(path)
            except OSError as exc:
                raise ChannelError(f"Cannot read file {path!r} from queue.") from exc
            return loads(bytes_to_str(payload))
        raise Empty()


class Transport(filesystem.Transport):
    Channel = Channel
