// Converts the npm package `bunny` (the Stanford bunny as a JS module of positions and cells)
// into assets/models/bunny.obj. Run once, from the repository root:
//
//   (cd /tmp && npm pack bunny && tar xzf bunny-1.0.1.tgz)
//   node tests/tools/bunny-to-obj.js /tmp/package > assets/models/bunny.obj
//
// The numbers are copied as the package writes them; faces become 1-based `f` lines. There are
// no normals and no `s` lines, as in the scanned original: lampa smooths it (normals = "auto").
const pkg = process.argv[2];
if (!pkg) {
  console.error("usage: node tests/tools/bunny-to-obj.js PATH-TO-UNPACKED-PACKAGE");
  process.exit(2);
}
const bunny = require(require("path").resolve(pkg));
const version = require(require("path").resolve(pkg, "package.json")).version;
const out = [
  `# The Stanford bunny (Stanford 3D Scanning Repository), from the npm package bunny ${version}`,
  "# by Mikola Lysenko (public domain); converted by tests/tools/bunny-to-obj.js.",
  `# ${bunny.positions.length} vertices, ${bunny.cells.length} triangles.`,
];
for (const p of bunny.positions) out.push(`v ${p[0]} ${p[1]} ${p[2]}`);
for (const c of bunny.cells) out.push(`f ${c[0] + 1} ${c[1] + 1} ${c[2] + 1}`);
process.stdout.write(out.join("\n") + "\n");
