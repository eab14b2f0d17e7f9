// Read an MCAP bag as Foxglove does, with its own libraries: @mcap/core (records, CRCs),
// @foxglove/rosmsg (the channels' ros2msg schemas) and @foxglove/rosmsg2-serialization (CDR).
// Prints one JSON line per channel ({"channel": topic, "schema", "fields"}) and per message
// ({"topic", "log_time", "publish_time", "message"}); 64-bit integers are exact JSON integers,
// non-finite floats the strings "NaN", "Infinity", "-Infinity". Exits 1 on anything it cannot read.
// usage: node read_bag.mjs BAG.mcap, or from stdin in the directory holding node_modules
// (test/foxglove_reader.py does that)
import { readFileSync } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const BIG = "__bigint__";
function replacer(key, value) {
  if (typeof value === "bigint") return BIG + value.toString();
  if (typeof value === "number" && !Number.isFinite(value)) return String(value);
  if (ArrayBuffer.isView(value)) return Array.from(value);
  return value;
}
function line(object) {
  const text = JSON.stringify(object, replacer);
  process.stdout.write(text.replace(new RegExp(`"${BIG}(-?\\d+)"`, "g"), "$1") + "\n");
}

const reader = new McapStreamReader({ validateCrcs: true });
reader.append(readFileSync(process.argv[2]));
const schemas = new Map();
const channels = new Map();
const text = new TextDecoder();
for (let record; (record = reader.nextRecord()); ) {
  if (record.type === "Schema") {
    schemas.set(record.id, record);
  } else if (record.type === "Channel" && !channels.has(record.id)) {   // summary repeats it
    const schema = schemas.get(record.schemaId);
    if (schema?.encoding !== "ros2msg" || record.messageEncoding !== "cdr") {
      throw new Error(`${record.topic}: schema ${schema?.encoding}, messages ${record.messageEncoding}`);
    }
    const definitions = parse(text.decode(schema.data), { ros2: true });
    channels.set(record.id, { topic: record.topic, reader: new MessageReader(definitions) });
    line({ channel: record.topic, schema: schema.name, fields: definitions[0].definitions.length });
  } else if (record.type === "Message") {
    const channel = channels.get(record.channelId);
    line({ topic: channel.topic, log_time: record.logTime, publish_time: record.publishTime,
           message: channel.reader.readMessage(record.data) });
  }
}
if (!reader.done()) throw new Error("the MCAP file ends in the middle of a record");
