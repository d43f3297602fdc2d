<?xml version="1.0" encoding="UTF-8"?>
<!--
  The treadmap Neo4j launcher: a tiny main class that runs Neo4j Community 5.26 LTS embedded with
  the Bolt connector on loopback. treadmap builds it once per machine (treadmap.server.build):

    mvn -q -B -f pom.xml -Dtreadmap.out=DIR compile dependency:copy-dependencies

  which compiles the launcher into DIR/classes and copies every runtime jar into DIR/lib. At run
  time no Maven is needed: java -cp "DIR/classes:DIR/lib/*" treadmap.launcher.Launcher ...
  Neo4j Community is GPL-3.0: see LICENSES.md in this folder.
-->
<project xmlns="http://maven.apache.org/POM/4.0.0"
         xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
         xsi:schemaLocation="http://maven.apache.org/POM/4.0.0 http://maven.apache.org/xsd/maven-4.0.0.xsd">
  <modelVersion>4.0.0</modelVersion>
  <groupId>treadmap</groupId>
  <artifactId>treadmap-neo4j-launcher</artifactId>
  <version>0.1.0</version>
  <packaging>jar</packaging>
  <name>treadmap Neo4j launcher</name>
  <licenses>
    <license>
      <name>GNU General Public License v3.0 (the launcher links Neo4j Community, GPL-3.0)</name>
      <url>https://www.gnu.org/licenses/gpl-3.0.txt</url>
    </license>
  </licenses>

  <properties>
    <neo4j.version>5.26.30</neo4j.version>
    <treadmap.out>${project.basedir}/target</treadmap.out>
    <maven.compiler.release>17</maven.compiler.release>
    <project.build.sourceEncoding>UTF-8</project.build.sourceEncoding>
  </properties>

  <dependencies>
    <dependency>
      <groupId>org.neo4j</groupId>
      <artifactId>neo4j</artifactId>
      <version>${neo4j.version}</version>
    </dependency>
  </dependencies>

  <build>
    <directory>${treadmap.out}</directory>
    <outputDirectory>${treadmap.out}/classes</outputDirectory>
    <plugins>
      <plugin>
        <groupId>org.apache.maven.plugins</groupId>
        <artifactId>maven-resources-plugin</artifactId>
        <version>3.3.1</version>
      </plugin>
      <plugin>
        <groupId>org.apache.maven.plugins</groupId>
        <artifactId>maven-compiler-plugin</artifactId>
        <version>3.13.0</version>
      </plugin>
      <plugin>
        <groupId>org.apache.maven.plugins</groupId>
        <artifactId>maven-dependency-plugin</artifactId>
        <version>3.8.1</version>
        <configuration>
          <outputDirectory>${treadmap.out}/lib</outputDirectory>
          <includeScope>runtime</includeScope>
          <overWriteIfNewer>true</overWriteIfNewer>
        </configuration>
      </plugin>
    </plugins>
  </build>
</project>
