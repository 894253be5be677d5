// Validate a .glb / .gltf with the Khronos glTF validator; prints its JSON report.
// Usage: node validate_gltf.mjs FILE   (gltf-validator from the npm registry, installed by make)
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";

const require = createRequire(process.cwd() + "/");
const validator = require("gltf-validator");
const file = process.argv[2];
const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
  uri: file,
  maxIssues: 100,
});
console.log(JSON.stringify(report, null, 1));
