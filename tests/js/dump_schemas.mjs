// Write official Foxglove JSON schemas from the installed @foxglove/schemas package as JSON files.
//
// Usage: node dump_schemas.mjs OUTDIR Name [Name ...]     e.g.  node dump_schemas.mjs out FrameTransform
//        node dump_schemas.mjs --print Name               prints one schema as JSON on stdout
//
// @foxglove/schemas >= 1.7 ships its JSON schemas as JavaScript objects (export
// "@foxglove/schemas/jsonschema") instead of schemas/jsonschema/*.json files; this script turns those
// objects into the files that testbench/foxglove_schemas/ vendors, and lets the tests check that the
// vendored copies equal the package's.
import { mkdirSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { join } from "node:path";

const require = createRequire(import.meta.url);
const schemas = require("@foxglove/schemas/jsonschema");
const pkgVersion = require("@foxglove/schemas/package.json").version;

const args = process.argv.slice(2);
if (args.length < 2) {
  console.error("usage: node dump_schemas.mjs OUTDIR|--print Name [Name ...]");
  process.exit(2);
}
const [out, ...names] = args;
for (const name of names) {
  const schema = schemas[name];
  if (!schema || typeof schema !== "object" || !schema.title) {
    console.error(`@foxglove/schemas ${pkgVersion} has no JSON schema named ${name}`);
    process.exit(2);
  }
  const text = JSON.stringify(schema, null, 2) + "\n";
  if (out === "--print") {
    process.stdout.write(text);
  } else {
    mkdirSync(out, { recursive: true });
    writeFileSync(join(out, `${name}.json`), text);
    console.error(`wrote ${join(out, `${name}.json`)} (${schema.title}, @foxglove/schemas ${pkgVersion})`);
  }
}
