/*
 * treadmap Neo4j launcher: runs Neo4j Community 5.26 LTS embedded with only the Bolt connector.
 *
 * Copyright (c) the treadmap authors. This file links Neo4j Community Edition, which is licensed
 * under the GNU General Public License v3.0; the launcher is therefore distributed under GPL-3.0
 * as well (see LICENSES.md in this folder). The rest of treadmap talks to it over Bolt only.
 *
 * Usage:
 *   java -Xmx512m -cp "classes:lib/*" treadmap.launcher.Launcher \
 *        --home DIR [--bind 127.0.0.1] [--port 0] [--pagecache 256m] [--auth] [--info FILE]
 *        [--watch-pid PID]
 *
 * With --auth the password of user "neo4j" is read from the environment variable
 * TREADMAP_NEO4J_PASSWORD (never from the command line, which other users can see).
 * The launcher refuses a non-loopback bind unless --auth is given. Once Bolt listens it writes a
 * small JSON file (--info, default HOME/launcher.json) with the pid and the actual Bolt port, and
 * prints the same JSON on stdout; it shuts the database down cleanly on SIGTERM/SIGINT, and
 * when the process --watch-pid names ends (so a test session's server never outlives it).
 */
package treadmap.launcher;

import java.io.IOException;
import java.io.Writer;
import java.net.InetAddress;
import java.net.UnknownHostException;
import java.nio.charset.StandardCharsets;
import java.nio.file.Files;
import java.nio.file.Path;
import java.nio.file.StandardCopyOption;
import java.util.LinkedHashMap;
import java.util.Map;
import java.util.concurrent.CountDownLatch;

import org.neo4j.configuration.connectors.ConnectorPortRegister;
import org.neo4j.configuration.connectors.ConnectorType;
import org.neo4j.dbms.api.DatabaseManagementService;
import org.neo4j.dbms.api.DatabaseManagementServiceBuilder;
import org.neo4j.graphdb.GraphDatabaseService;
import org.neo4j.graphdb.QueryExecutionException;
import org.neo4j.internal.helpers.HostnamePort;
import org.neo4j.kernel.internal.GraphDatabaseAPI;

public final class Launcher {

    private Launcher() {
    }

    private static void fail(int code, String message) {
        System.err.println("treadmap-neo4j: " + message);
        System.exit(code);
    }

    private static boolean isLoopback(String host) {
        try {
            for (InetAddress a : InetAddress.getAllByName(host)) {
                if (!a.isLoopbackAddress()) {
                    return false;
                }
            }
            return true;
        } catch (UnknownHostException e) {
            return false;
        }
    }

    private static String json(Map<String, Object> values) {
        StringBuilder sb = new StringBuilder("{");
        boolean first = true;
        for (Map.Entry<String, Object> e : values.entrySet()) {
            if (!first) {
                sb.append(", ");
            }
            first = false;
            sb.append('"').append(e.getKey()).append("\": ");
            Object v = e.getValue();
            if (v instanceof Number || v instanceof Boolean) {
                sb.append(v);
            } else {
                sb.append('"').append(String.valueOf(v).replace("\\", "\\\\").replace("\"", "\\\""))
                        .append('"');
            }
        }
        return sb.append('}').toString();
    }

    public static void main(String[] args) throws Exception {
        Path home = null;
        String bind = "127.0.0.1";
        int port = 0;
        String pagecache = "256m";
        boolean auth = false;
        Path info = null;
        long watchPid = 0;
        for (int i = 0; i < args.length; i++) {
            String a = args[i];
            String next = i + 1 < args.length ? args[i + 1] : null;
            switch (a) {
                case "--home" -> { home = Path.of(next); i++; }
                case "--bind" -> { bind = next; i++; }
                case "--port" -> { port = Integer.parseInt(next); i++; }
                case "--pagecache" -> { pagecache = next; i++; }
                case "--info" -> { info = Path.of(next); i++; }
                case "--watch-pid" -> { watchPid = Long.parseLong(next); i++; }
                case "--auth" -> auth = true;
                default -> fail(2, "unknown argument " + a);
            }
        }
        if (home == null) {
            fail(2, "--home DIR is required");
        }
        if (!isLoopback(bind) && !auth) {
            fail(3, "refusing to bind Bolt to non-loopback address " + bind + " without --auth");
        }
        String password = System.getenv("TREADMAP_NEO4J_PASSWORD");
        if (auth && (password == null || password.length() < 8)) {
            fail(2, "--auth needs TREADMAP_NEO4J_PASSWORD (at least 8 characters)");
        }
        home = home.toAbsolutePath();
        if (info == null) {
            info = home.resolve("launcher.json");
        }
        Files.createDirectories(home.resolve("conf"));
        Files.deleteIfExists(info);

        // Raw settings go through a properties file so Neo4j validates every name strictly.
        Map<String, String> conf = new LinkedHashMap<>();
        conf.put("server.bolt.enabled", "true");
        conf.put("server.bolt.listen_address", bind + ":" + port);
        conf.put("server.bolt.advertised_address", bind + ":" + port);
        conf.put("server.bolt.tls_level", "DISABLED");
        conf.put("server.http.enabled", "false");
        conf.put("server.https.enabled", "false");
        conf.put("dbms.usage_report.enabled", "false");
        conf.put("dbms.security.auth_enabled", Boolean.toString(auth));
        conf.put("server.memory.pagecache.size", pagecache);
        conf.put("db.tx_log.rotation.retention_policy", "2 files");
        conf.put("db.tx_log.preallocate", "false");
        conf.put("db.shutdown_transaction_end_timeout", "2s");
        // Bolt waits 5 s twice for idle connections and its thread pool by default: stop fast.
        conf.put("internal.server.bolt.connection_shutdown_wait_time", "200ms");
        conf.put("internal.server.bolt.thread_pool_shutdown_wait_time", "200ms");
        conf.put("internal.dbms.bolt.netty_server_shutdown_quiet_period", "0");
        conf.put("internal.dbms.bolt.netty_server_shutdown_timeout", "2s");
        Path confFile = home.resolve("conf").resolve("neo4j.conf");
        try (Writer w = Files.newBufferedWriter(confFile, StandardCharsets.UTF_8)) {
            w.write("# written by treadmap.launcher.Launcher at every start; edits are overwritten\n");
            for (Map.Entry<String, String> e : conf.entrySet()) {
                w.write(e.getKey() + "=" + e.getValue() + "\n");
            }
        }

        final DatabaseManagementService dbms;
        try {
            dbms = new DatabaseManagementServiceBuilder(home).loadPropertiesFromFile(confFile).build();
        } catch (RuntimeException e) {
            System.err.println("treadmap-neo4j: cannot start Neo4j: " + e);
            System.exit(5);
            return;
        }
        final CountDownLatch stopped = new CountDownLatch(1);
        final Path infoFile = info;
        Runtime.getRuntime().addShutdownHook(new Thread(() -> {
            try {
                Files.deleteIfExists(infoFile);
            } catch (IOException ignored) {
                // best effort
            }
            dbms.shutdown();
            stopped.countDown();
        }, "treadmap-neo4j-shutdown"));

        if (watchPid > 0) {
            // tied to another process (e.g. a test session): shut down cleanly when it ends
            ProcessHandle.of(watchPid).ifPresentOrElse(
                    p -> p.onExit().thenRun(() -> System.exit(0)),
                    () -> System.exit(0));
        }
        try {
            serve(dbms, auth, password, bind, infoFile);
        } catch (Exception e) {
            // the database threads are not daemons: exit explicitly (the hook shuts down)
            System.err.println("treadmap-neo4j: start failed: " + e);
            System.exit(5);
        }
        stopped.await();
    }

    private static void serve(DatabaseManagementService dbms, boolean auth, String password,
                              String bind, Path infoFile) throws IOException {
        GraphDatabaseService db = dbms.database("neo4j");
        db.executeTransactionally("RETURN 1");
        if (auth) {
            GraphDatabaseService system = dbms.database("system");
            try {
                system.executeTransactionally(
                        "ALTER USER neo4j SET PASSWORD $pw CHANGE NOT REQUIRED",
                        Map.of("pw", password));
            } catch (QueryExecutionException e) {
                // a restart with the same password: Neo4j refuses to "change" it, which is fine
                if (!String.valueOf(e.getMessage()).contains("cannot be the same")) {
                    throw e;
                }
            }
        }
        HostnamePort bolt = ((GraphDatabaseAPI) db).getDependencyResolver()
                .resolveDependency(ConnectorPortRegister.class)
                .getLocalAddress(ConnectorType.BOLT);
        if (bolt == null) {
            fail(4, "the Bolt connector did not start");
        }
        Map<String, Object> out = new LinkedHashMap<>();
        out.put("pid", ProcessHandle.current().pid());
        out.put("host", bind);
        out.put("port", bolt.getPort());
        out.put("auth", auth);
        out.put("neo4j", org.neo4j.kernel.internal.Version.getNeo4jVersion());
        String text = json(out);
        Path tmp = infoFile.resolveSibling(infoFile.getFileName() + ".tmp");
        Files.writeString(tmp, text + "\n", StandardCharsets.UTF_8);
        Files.move(tmp, infoFile, StandardCopyOption.ATOMIC_MOVE, StandardCopyOption.REPLACE_EXISTING);
        System.out.println(text);
        System.out.flush();
    }
}
