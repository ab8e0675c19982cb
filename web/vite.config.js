// Vite build of the viewer: web/index.html + web/src -> web/dist (served by mapserver at /).
// Relative asset paths, so the viewer works under any path prefix.
import { defineConfig } from 'vite';

export default defineConfig({
  base: './',
  build: {
    outDir: 'dist',
    emptyOutDir: true,
    target: 'es2022',
    chunkSizeWarningLimit: 800,
  },
  server: {
    // `npm run dev`: proxy the API to a local mapserver (MAPSERVER_HTTP, default :8080).
    proxy: {
      '/api': process.env.MAPSERVER_HTTP || 'http://127.0.0.1:8080',
      '/metrics': process.env.MAPSERVER_HTTP || 'http://127.0.0.1:8080',
    },
  },
});
