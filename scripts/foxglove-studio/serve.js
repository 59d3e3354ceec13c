// A static server with HTTP Range support (Studio's remote-file source reads by range).
const http = require("http"), fs = require("fs"), path = require("path");
const root = __dirname, port = +process.argv[2];
const types = { ".html": "text/html", ".js": "application/javascript", ".mcap": "application/octet-stream", ".wasm": "application/wasm" };
http.createServer((req, res) => {
  const p = path.join(root, decodeURIComponent(new URL(req.url, "http://x").pathname));
  if (!p.startsWith(root) || !fs.existsSync(p) || fs.statSync(p).isDirectory()) { res.writeHead(404); return res.end(); }
  const size = fs.statSync(p).size, h = { "Content-Type": types[path.extname(p)] || "application/octet-stream", "Accept-Ranges": "bytes", "Access-Control-Allow-Origin": "*" };
  const m = /bytes=(\d+)-(\d*)/.exec(req.headers.range || "");
  if (m) { const a = +m[1], b = m[2] ? Math.min(+m[2], size - 1) : size - 1;
    res.writeHead(206, { ...h, "Content-Range": `bytes ${a}-${b}/${size}`, "Content-Length": b - a + 1 });
    return fs.createReadStream(p, { start: a, end: b }).pipe(res); }
  res.writeHead(200, { ...h, "Content-Length": size }); fs.createReadStream(p).pipe(res);
}).listen(port, "127.0.0.1");
