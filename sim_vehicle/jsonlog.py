"""MCAP logs of the vehicle and the link emulator, on the ground station's log writer.

:class:`gcs.log.mcaplog.McapLog` does the work (bounded queue, writer thread, small chunks, a
readable file after a kill); :class:`TopicSchemaLog` only registers our own topics with
their own jsonschema schemas instead of the ground station's topic table.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from gcs.log.mcaplog import McapLog


class TopicSchemaLog(McapLog):
    """An :class:`McapLog` whose topics and schemas are given: ``{topic: schema}``."""

    def __init__(
        self,
        path: str | Path,
        schemas: Mapping[str, Mapping[str, Any]],
        metadata: Mapping[str, str] | None = None,
    ) -> None:
        self._topic_schemas = {topic: dict(schema) for topic, schema in schemas.items()}
        super().__init__(path, metadata=metadata)

    def _schema(self, topic: str) -> tuple[str, Mapping[str, Any]]:
        schema = self._topic_schemas.get(topic)
        if schema is None:
            return super()._schema(topic)
        return str(schema.get("title", topic.strip("/").replace("/", "."))), schema


def object_schema(
    title: str, properties: Mapping[str, Any], required: list[str] | None = None
) -> dict[str, Any]:
    """A jsonschema for a flat record."""
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": dict(properties),
        "required": list(required if required is not None else properties),
    }


NUMBER: dict[str, Any] = {"type": "number"}
NULLABLE_NUMBER: dict[str, Any] = {"type": ["number", "null"]}
INTEGER: dict[str, Any] = {"type": "integer"}
NULLABLE_INTEGER: dict[str, Any] = {"type": ["integer", "null"]}
STRING: dict[str, Any] = {"type": "string"}
BOOLEAN: dict[str, Any] = {"type": "boolean"}


def array_of(item: Mapping[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": dict(item)}
