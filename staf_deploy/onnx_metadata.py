"""An ONNX model's metadata_props read straight from the file's protobuf bytes.

The runtime needs the model card before it builds a session (the card decides the engine), and
has no onnx package; building a throwaway onnxruntime session just to read it costs time and
memory. ModelProto keeps metadata_props in field 14, each a StringStringEntryProto (key = 1,
value = 2); every other field is skipped by its wire type.
"""

METADATA_PROPS = 14
VARINT, FIXED64, LENGTH_DELIMITED, FIXED32 = 0, 1, 2, 5


class NotProtobuf(ValueError):
    pass


def read_metadata(path):
    """{key: value} of the model's metadata_props; NotProtobuf if the bytes do not parse."""
    with open(path, "rb") as model:
        data = memoryview(model.read())
    metadata = {}
    for number, value in fields(data):
        if number == METADATA_PROPS:
            entry = dict(fields(value))
            metadata[bytes(entry.get(1, b"")).decode()] = bytes(entry.get(2, b"")).decode()
    return metadata


def fields(data):
    """(field number, value) of each length-delimited field of one message; others skipped."""
    position = 0
    while position < len(data):
        key, position = varint(data, position)
        number, wire_type = key >> 3, key & 7
        if wire_type == VARINT:
            _, position = varint(data, position)
        elif wire_type == FIXED64:
            position += 8
        elif wire_type == FIXED32:
            position += 4
        elif wire_type == LENGTH_DELIMITED:
            length, position = varint(data, position)
            if position + length > len(data):
                raise NotProtobuf("a field runs past the end of the file")
            yield number, data[position:position + length]
            position += length
        else:
            raise NotProtobuf(f"wire type {wire_type}")
        if number == 0:
            raise NotProtobuf("field number 0")


def varint(data, position):
    value, shift = 0, 0
    while True:
        if position >= len(data) or shift > 63:
            raise NotProtobuf("truncated varint")
        byte = data[position]
        value |= (byte & 0x7F) << shift
        position += 1
        shift += 7
        if not byte & 0x80:
            return value, position
