// Validates Kubernetes manifests (a JSON array of objects) against the Kubernetes API schemas of
// the npm package kubernetes-models (its validate(): types, required fields, enums).
// Usage: node validate_k8s.mjs NODE_MODULES_DIR MANIFESTS.json
import { readFileSync } from "node:fs";

const [dir, file] = process.argv.slice(2);
const groups = { v1: "v1", "batch/v1": "batch/v1" };
const docs = JSON.parse(readFileSync(file, "utf8"));
let bad = 0;
for (const doc of docs) {
  const group = groups[doc.apiVersion];
  if (!group) {
    console.log(`${doc.kind}: apiVersion ${doc.apiVersion} not checked here`);
    bad++;
    continue;
  }
  const mod = await import(`${dir}/kubernetes-models/${group}/index.js`);
  const Kind = mod[doc.kind];
  if (!Kind) {
    console.log(`${doc.kind}: unknown kind in ${doc.apiVersion}`);
    bad++;
    continue;
  }
  try {
    new Kind(doc).validate();
  } catch (e) {
    console.log(`${doc.kind} ${doc.metadata?.name}: ${e.message}`);
    bad++;
  }
}
if (bad) {
  console.log(`${bad} of ${docs.length} manifests invalid`);
  process.exit(1);
}
console.log(`${docs.length} manifests valid`);
